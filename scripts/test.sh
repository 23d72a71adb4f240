#!/usr/bin/env bash
# Set up .venv with the test tools and run the whole test suite: ruff, then pytest.
# Extra arguments go to pytest (e.g. scripts/test.sh -m "not slow"). Tests run in parallel on
# every core (pytest-xdist; BERTCTL_TEST_WORKERS=0 runs them in one process).
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --test || exit $?
.venv/bin/ruff check . || exit $?
.venv/bin/ruff format --check . || exit $?
.venv/bin/python -m pytest -n "${BERTCTL_TEST_WORKERS:-auto}" "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "test.sh: pytest collected no tests; that is a failure" >&2
  exit 1
fi
exit "$rc"
