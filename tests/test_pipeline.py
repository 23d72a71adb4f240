"""The whole pipeline (``demo`` / ``reproduce``): every stage runs, and re-running resumes."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from bertctl.cli.pipeline import PipelineRequest, run_pipeline
from bertctl.errors import ConfigError, UnknownNameError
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
