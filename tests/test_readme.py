"""The README's first screen tells a new user the truth: the numbers it states come from the
code and the suite, and it holds no run log (dates, trial numbers, the machine's CPU)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bertctl.core.model import DEFAULT_MODEL

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
FIRST_SCREEN = "\n".join(README.splitlines()[:40])


def _whole_suite_collected(config: pytest.Config) -> bool:
    """Whether this run collected the whole suite: no -k, no -m, no file or node selection."""
    if config.option.keyword or config.option.markexpr:
        return False
    tests = (ROOT / "tests").resolve()
    args = [Path(str(a).split("::")[0]).resolve() for a in config.args] or [ROOT.resolve()]
    return all(a in (tests, ROOT.resolve()) for a in args)


def test_the_readme_states_the_suites_size_to_the_nearest_hundred(request: pytest.FixtureRequest) -> None:
    if not _whole_suite_collected(request.config):
        pytest.skip("only a run of the whole suite knows its size")
    stated = re.search(r"about ([\d,]+) tests", README)
    assert stated, "the README no longer states the suite's size as 'about N tests'"
    count = len(request.session.items)
    assert abs(int(stated.group(1).replace(",", "")) - count) <= 50, f"the suite collects {count} tests"


def test_the_readme_names_the_default_model_the_code_uses() -> None:
    named = re.search(r"The default robot model is\s+`(\w[\w-]*)`", README)
    assert named, "the README no longer names the default robot model"
    assert named.group(1) == DEFAULT_MODEL
    assert (ROOT / "models" / f"{DEFAULT_MODEL}.toml").is_file()


@pytest.mark.parametrize(
    ("what", "pattern"),
    [
        ("a date", r"\b(19|20)\d\d\b"),
        ("a trial number", r"\btrial[- ]?#?\d+"),
        ("a CPU model", r"Xeon|Intel|AMD|EPYC|Ryzen|Apple M\d"),
    ],
)
def test_the_readmes_first_screen_is_no_run_log(what: str, pattern: str) -> None:
    found = re.search(pattern, FIRST_SCREEN, flags=re.IGNORECASE)
    assert found is None, f"the README's first 40 lines hold {what}: {found.group(0)!r}"


def test_the_readme_begins_with_the_two_commands_ci_runs() -> None:
    block = re.search(r"```bash\n(.*?)```", README, flags=re.S)
    assert block is not None
    assert block.group(1).split("\n")[:2] == ["scripts/setup.sh && .venv/bin/bertctl demo", "scripts/test.sh"]
    assert "scripts/test.sh" in (ROOT / ".ci" / "run").read_text()
