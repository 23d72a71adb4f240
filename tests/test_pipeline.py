"""The whole pipeline (``demo`` / ``reproduce``): every stage runs, and re-running resumes."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from bertctl.errors import ConfigError, UnknownNameError
from bertctl.pipeline import PipelineRequest, rl_verdict, run_pipeline
from bertctl.rl import list_runs
from tests.conftest import bertctl_command

pytestmark = pytest.mark.sim


def test_the_pipeline_runs_every_stage_and_a_rerun_reuses_them(tmp_path: Path) -> None:
    db = tmp_path / "demo.db"
    request = PipelineRequest(
        gait="trot", trials=4, top=1, episodes=1, study="demo-trot", storage=str(db), n_jobs=1,
        out=tmp_path / "report", rl_steps=150, rl_preset="smoke",
    )  # fmt: skip
    first = run_pipeline(request)
    assert first.training is not None and first.training.status == "finished"
    main = first.report.tables[0]
    assert main.cells["Speed (m/s)", "CPG+RL optimized"].episodes == 1
    assert main.sources["CPG+RL optimized"].startswith(f"run-{first.training.run_id} (preset smoke")
    again = run_pipeline(request)
    assert again.training is None  # the finished run with the same settings is reused
    verdict = rl_verdict(again)
    assert verdict is not None and verdict.lines() == rl_verdict(first).lines()  # the same words
    assert again.optimization.complete == first.optimization.complete
    assert [r["status"] for r in list_runs(str(db))] == ["finished"]


def test_bad_pipeline_settings_fail_before_any_stage(tmp_path: Path) -> None:
    with pytest.raises(UnknownNameError, match="unknown preset"):
        PipelineRequest(gait="trot", trials=4, top=1, episodes=1, rl_steps=10, rl_preset="nope")
    with pytest.raises(ConfigError, match="--rl-steps"):
        PipelineRequest(gait="trot", trials=4, top=1, episodes=1, rl_steps=-1)
    db = tmp_path / "x.db"
    proc = subprocess.run(
        bertctl_command("demo", "--storage", str(db), "--rl-preset", "nope"), capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert not db.exists()


@pytest.mark.slow
def test_demo_json_reports_every_stage(tmp_path: Path) -> None:
    db = tmp_path / "demo.db"
    proc = subprocess.run(
        bertctl_command(
            "demo", "--trials", "3", "--episodes", "1", "--rl-steps", "120", "--rl-preset", "smoke",
            "--storage", str(db), "--out", str(tmp_path / "report"), "--json",
        ),
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["training"]["status"] == "finished" and data["training"]["steps_done"] == 120
    assert (tmp_path / "report" / "report.html").is_file()


def _with_speeds(
    rl: tuple[float, float, float] | None,
    cpg: tuple[float, float, float],
    rl_steps: int = 4000,
    ratio: tuple[float, float, float] | None = None,
    trained: bool = True,
):
    """A pipeline result whose main table holds these (mean, low, high) speeds over 3 episodes
    and, if given, CPG+RL's speed ratio over its CPG (ratio, low, high). ``trained`` False: a
    re-run that reused the finished RL run (its ``training`` is None)."""
    from types import SimpleNamespace

    from bertctl.core.stats import Estimate
    from bertctl.report.paper_tables import Cell

    cells = {("Speed (m/s)", "CPG optimized"): Cell(estimate=Estimate(*cpg, n=3), episodes=3)}
    if rl is not None:
        cells["Speed (m/s)", "CPG+RL optimized"] = Cell(estimate=Estimate(*rl, n=3), episodes=3)
    speed_vs_cpg = {}
    if ratio is not None:
        speed_vs_cpg["CPG+RL optimized"] = dict(zip(("ratio", "ci_low", "ci_high"), ratio, strict=True))
    table = SimpleNamespace(title="trot, nominal", rows=["Speed (m/s)"], cells=cells, speed_vs_cpg=speed_vs_cpg)
    training = SimpleNamespace(steps_done=rl_steps) if trained else None
    return SimpleNamespace(report=SimpleNamespace(tables=[table]), training=training, rl_steps=rl_steps)


def _lines(result) -> list[str]:
    return rl_verdict(result).lines()


def test_the_demos_last_two_lines_give_the_numbers_then_whether_cpg_rl_kept_up() -> None:
    from bertctl.pipeline.verdict import MAX_LINE_CHARS

    above = _lines(_with_speeds((0.44, 0.42, 0.46), (0.43, 0.41, 0.45)))
    assert above == [
        "CPG+RL 0.440 m/s vs CPG 0.430 m/s: 1.023x, 3 episodes, 4000 RL steps",
        "CPG+RL is at or above the CPG it started from",
    ]
    close = _lines(_with_speeds((0.42, 0.40, 0.44), (0.43, 0.41, 0.45)))
    assert close[0].startswith("CPG+RL 0.420 m/s vs CPG 0.430 m/s: 0.977x, 3 episodes")
    assert close[1].startswith("CPG+RL is below its CPG: not a measured loss; why: ")
    worse = _lines(_with_speeds((0.30, 0.28, 0.32), (0.43, 0.41, 0.45), rl_steps=8000))
    assert worse[0].endswith("8000 RL steps") and "a measured loss" in worse[1] and "not a" not in worse[1]
    assert "report.html" in worse[1]  # the reason (the motors at their velocity cap) is in the report
    assert rl_verdict(_with_speeds(None, (0.43, 0.41, 0.45))) is None  # no RL stage: no verdict
    # where the table has the speed ratio's interval, it decides: overlapping arms' intervals
    # with a ratio interval below 1 are a measured loss (the demo of 2026-12-21 said otherwise)
    paired = _lines(_with_speeds((0.395, 0.385, 0.410), (0.423, 0.405, 0.44), ratio=(0.934, 0.896, 0.975)))
    assert "0.934x [0.896, 0.975]" in paired[0] and "a measured loss" in paired[1] and "not a" not in paired[1]
    level = _lines(_with_speeds((0.42, 0.40, 0.44), (0.43, 0.41, 0.45), ratio=(0.977, 0.93, 1.02)))
    assert "not a measured loss" in level[1]
    for lines in (above, close, worse, paired, level):
        assert len(lines) == 2 and all(len(line) <= MAX_LINE_CHARS for line in lines), lines
    longest = _lines(_with_speeds((10.395, 0.385, 0.41), (10.423, 0.4, 0.44), 100_000_000, (0.934, 0.896, 0.975)))
    assert all(len(line) <= MAX_LINE_CHARS for line in longest), longest


def test_a_rerun_that_reuses_the_rl_run_ends_in_the_same_words() -> None:
    """The demo of issue 26 said "after 4000 RL steps" and, re-run, "after its RL steps"."""
    for speeds in (((0.42, 0.40, 0.44), (0.43, 0.41, 0.45)), ((0.30, 0.28, 0.32), (0.43, 0.41, 0.45))):
        assert _lines(_with_speeds(*speeds)) == _lines(_with_speeds(*speeds, trained=False))


def test_the_demo_trains_the_authors_preset_past_its_warm_up() -> None:
    from bertctl.pipeline import DEMO
    from bertctl.rl import get_preset

    preset = get_preset(DEMO.rl_preset)
    assert DEMO.rl_preset == "authors" == PipelineRequest(gait="trot", trials=1, top=1, episodes=1).rl_preset
    assert preset.zero_init_policy and DEMO.rl_steps >= 2 * preset.learning_starts


def test_the_reports_provenance_lists_each_command_once() -> None:
    """demo writes through optimize, evaluate and train: its report listed ``bertctl demo`` twice."""
    from bertctl.report.page import command_history

    history = command_history(
        [
            {"command_line": "bertctl demo", "bertctl_version": "1", "started_at": "t1"},
            {"command_line": "bertctl demo", "bertctl_version": "1", "started_at": "t2"},
            {"command_line": "bertctl evaluate --top 3", "bertctl_version": "1", "started_at": "t3"},
            {"command_line": "bertctl demo", "bertctl_version": "2", "started_at": "t4"},
        ]
    )
    assert [(h["command_line"], h["started_at"], h["last_at"]) for h in history] == [
        ("bertctl demo", "t1", "t4"),
        ("bertctl evaluate --top 3", "t3", None),
    ]
