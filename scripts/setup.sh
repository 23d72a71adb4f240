#!/usr/bin/env bash
# Create .venv and install bertctl into it (editable). Idempotent: re-running only tops up.
#   scripts/setup.sh          the tool
#   scripts/setup.sh --test   the tool and its test tools (pytest, ruff)
# BERTCTL_TORCH=gpu takes constraints/gpu.txt (CUDA build of torch) instead of the CPU pin.
set -euo pipefail
cd "$(dirname "$0")/.."
python="${PYTHON:-python3}"
extras=""
[ "${1:-}" = "--test" ] && extras="[test]"
constraints="constraints/${BERTCTL_TORCH:-cpu}.txt"
[ -f "$constraints" ] || { echo "setup: no constraints file $constraints" >&2; exit 2; }
[ -x .venv/bin/python ] || "$python" -m venv .venv
log=.venv/setup.log
if ! .venv/bin/python -m pip install --disable-pip-version-check -c "$constraints" -e ".${extras}" >"$log" 2>&1; then
  grep -v "is ignored: it is neither a file nor a directory" "$log" | tail -n 30 >&2
  echo "setup: pip install failed; full log in $log" >&2
  exit 1
fi
.venv/bin/python -c "import bertctl, torch; print('bertctl', bertctl.__version__, '| torch', torch.__version__)"
