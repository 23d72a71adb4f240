"""``bertctl report``, ``studies`` and ``trials``: tables from stored episodes, figures, bad input."""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
import subprocess
from pathlib import Path

import optuna
import pytest
import sqlalchemy as sa
from sqlalchemy.orm import Session

from bertctl.core.stats import bootstrap_mean
from bertctl.errors import ConfigError, StorageError, StudyError, UnknownNameError
from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.report.build import ReportRequest, build_report
from bertctl.study.metadata import optimized_cpg
from bertctl.study.schema import Episode
from tests.conftest import bertctl_command

# Tables, formats and bad input from studies made on the fake robot; a test whose report draws
# figures needs PyBullet (the figures show a trajectory recorded in simulation) and is marked.


@pytest.fixture(scope="module")
def study_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A storage with an evaluated trot study and an evaluated pronk study."""
    db = tmp_path_factory.mktemp("report") / "bertctl.db"
    optimize(OptimizeRequest(gait="trot", trials=4, storage=str(db), seed=1, backend="fake"))
    evaluate(EvaluateRequest(storage=str(db), study="trot", top=2, episodes=2, backend="fake"))
    optimize(OptimizeRequest(gait="pronk", trials=3, storage=str(db), seed=1, backend="fake"))
    evaluate(EvaluateRequest(storage=str(db), study="pronk", top=1, episodes=2, backend="fake"))
    return db


@pytest.fixture
def db(study_db: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "bertctl.db"
    shutil.copy(study_db, copy)
    return copy


def _rows(db: Path, study: str) -> list[Episode]:
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        rows = list(session.scalars(sa.select(Episode).where(Episode.study_name == study)))
        session.expunge_all()
    engine.dispose()
    return rows


def test_a_table_cell_is_recomputed_from_the_database_rows(db: Path, tmp_path: Path) -> None:
    build_report(ReportRequest(storage=str(db), out=tmp_path / "r", formats=("json",), figures=False))
    tables = {t["study"]: t for t in json.loads((tmp_path / "r" / "tables.json").read_text())}
    optimized = optimized_cpg(optuna.load_study(study_name="trot", storage=f"sqlite:///{db}"))
    rows = _rows(db, "trot")
    speeds = [r.speed_mps for r in rows if r.candidate == optimized["candidate"]]
    expected = bootstrap_mean(speeds)
    cell = tables["trot"]["cells"]["Speed (m/s)"]["CPG optimized"]
    assert cell == pytest.approx(expected.as_dict())
    assert cell["n"] == len(speeds) == 2
    hand = [r.mean_ratio for r in rows if r.candidate == "hand-tuned"]
    assert tables["trot"]["cells"]["Mean R"]["CPG hand-tuned"]["mean"] == pytest.approx(sum(hand) / len(hand))
    pronk_rows = [r for r in _rows(db, "pronk") if r.candidate == "hand-tuned"]
    drift = [json.loads(r.metrics_json)["reward_terms"]["drift_cost"] for r in pronk_rows]
    assert tables["pronk"]["cells"]["Drift cost"]["CPG hand-tuned"]["mean"] == pytest.approx(sum(drift) / len(drift))
    assert tables["pronk"]["cells"]["Failures"]["CPG hand-tuned"] == {
        "count": sum(r.fell for r in pronk_rows),
        "episodes": 2,
    }


def test_layouts_follow_the_paper_and_empty_columns_say_why(db: Path, tmp_path: Path) -> None:
    result = build_report(ReportRequest(storage=str(db), out=tmp_path / "r", formats=("json",), figures=False))
    by_study = {t.study: t for t in result.tables}
    assert by_study["trot"].columns == [
        "RL",
        "CPG hand-tuned",
        "CPG optimized",
        "CPG+RL hand-tuned",
        "CPG+RL optimized",
    ]
    assert by_study["trot"].rows == ["Speed (m/s)", "Mean R", "Steady R"]
    assert by_study["pronk"].rows == [
        "Mean reward",
        "Drift cost",
        "Angular vel. cost",
        "Max height (cm)",
        "Failures",
        "Mean R",
        "Steady R",
    ]
    assert set(by_study["trot"].missing) == {"RL", "CPG+RL hand-tuned", "CPG+RL optimized"}
    assert all("no RL run" in why for why in by_study["trot"].missing.values())
    assert by_study["trot"].cells["Speed (m/s)", "RL"].text() == "—"


def test_results_json_holds_each_studys_arms_from_the_same_episodes_as_the_tables(db: Path, tmp_path: Path) -> None:
    results = tmp_path / "results"
    proc = subprocess.run(
        bertctl_command("report", "--storage", str(db), "--out", str(tmp_path / "r"), "--no-figures",
                        "--format", "csv", "--results-json", str(results)),
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in results.iterdir()) == ["pronk-rl.json", "trot-rl.json"]
    trot = json.loads((results / "trot-rl.json").read_text())
    assert list(trot["arms"]) == [
        "rl-scratch",
        "cpg-hand-tuned",
        "cpg-optimized",
        "cpg+rl-hand-tuned",
        "cpg+rl-optimized",
    ]
    optimized = optimized_cpg(optuna.load_study(study_name="trot", storage=f"sqlite:///{db}"))["candidate"]
    speeds = sorted(r.speed_mps for r in _rows(db, "trot") if r.candidate == optimized)
    arm = trot["arms"]["cpg-optimized"]
    assert arm["over"] == "episodes" and arm["episodes"] == len(speeds) == 2 and arm["n_seeds"] is None
    assert arm["speed_mps"]["iqm"] == pytest.approx(sum(speeds) / 2)  # with 2 values the IQM is the mean
    assert arm["speed_mps"]["ci_low"] == pytest.approx(speeds[0]) and arm["speed_mps"]["ci_high"] <= speeds[1]
    assert trot["arms"]["rl-scratch"]["episodes"] == 0 and "no RL run" in trot["arms"]["rl-scratch"]["missing"]
    pronk = json.loads((results / "pronk-rl.json").read_text())
    assert "rl-scratch" not in pronk["arms"] and "angular_cost" in pronk["arms"]["cpg-hand-tuned"]
    assert "angular_cost" not in trot["arms"]["cpg-hand-tuned"] and "push" not in trot
    header = (tmp_path / "r" / "seeds.csv").read_text().splitlines()
    assert header[0].startswith("study,gait,condition,column,label,group,over,run,run_id,seed,status")
    assert len(header) == 1  # no RL arm: no seed rows
    refused = subprocess.run(
        bertctl_command("report", "--storage", str(db), "--sweep", "trot", "--results-json", str(results)),
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert refused.returncode == 2 and "--results-json" in refused.stderr


@pytest.mark.sim
def test_every_format_is_written(db: Path, tmp_path: Path) -> None:
    out = tmp_path / "r"
    result = build_report(ReportRequest(storage=str(db), out=out, clips=False))
    names = {p.name for p in result.files}
    assert {"tables.md", "tables.csv", "seeds.csv", "tables.tex", "tables.json", "summary.json", "report.html"} <= names
    assert {"trot-optimization-history.png", "trot-gait-pattern.svg", "pronk-pronk-energy.png"} <= names
    assert all(p.stat().st_size > 0 for p in result.files)
    latex = (out / "tables.tex").read_text()
    assert r"\toprule" in latex and r"\bottomrule" in latex
    markdown = (out / "tables.md").read_text()
    assert "| Speed (m/s)" in markdown and "because no RL run" in markdown
    assert "| Swing duration (s)" in markdown and "(most reliable)" in markdown
    assert "paper optimized" in markdown and "optimized / hand-tuned mean speed:" in markdown
    records = list(csv.DictReader(io.StringIO((out / "tables.csv").read_text())))
    assert len(records) == 3 * 5 + 7 * 4  # Table I cells + Table II cells
    assert all(r["count"] != "" for r in records)
    html = (out / "report.html").read_text()
    sources = re.findall(r'src="([^"]+)"', html)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)  # self-contained
    assert "<code>bertctl optimize" in html or "<code></code>" in html  # provenance: the command lines
    assert "Simulation against the paper&#x27;s Table I," in html and "sim / paper" in html


def test_by_default_a_calibration_study_beside_the_optimizations_is_left_out(db: Path, tmp_path: Path) -> None:
    calibration = optuna.create_study(study_name="calibration-x", storage=f"sqlite:///{db}", direction="minimize")
    calibration.set_user_attr("bertctl_calibration", "paper")
    calibration.add_trial(optuna.trial.create_trial(params={}, distributions={}, value=0.5))
    result = build_report(ReportRequest(storage=str(db), out=tmp_path / "r", formats=("json",), figures=False))
    assert sorted(t.study for t in result.tables) == ["pronk", "trot"]
    with pytest.raises(StudyError, match="not made by bertctl optimize"):  # asked for by name: refused
        build_report(ReportRequest(storage=str(db), studies=("calibration-x",), out=tmp_path / "s", figures=False))


@pytest.mark.sim
def test_a_missing_trajectory_is_recorded_once(db: Path, tmp_path: Path) -> None:
    first = build_report(ReportRequest(storage=str(db), out=tmp_path / "a", formats=("md",)))
    assert sorted(first.recorded_trajectories) == [f"pronk/{_optimized(db, 'pronk')}", f"trot/{_optimized(db, 'trot')}"]
    assert len(first.rendered_clips) == 4  # hand-tuned and optimized of each study; no RL run
    second = build_report(ReportRequest(storage=str(db), out=tmp_path / "b", formats=("md",)))
    assert second.recorded_trajectories == [] and second.rendered_clips == []


def _optimized(db: Path, study: str) -> str:
    return optimized_cpg(optuna.load_study(study_name=study, storage=f"sqlite:///{db}"))["candidate"]


@pytest.mark.sim
def test_the_html_report_renders_in_headless_chromium(db: Path, tmp_path: Path) -> None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("chromium is not installed (apt-get install chromium); see docs/report.md for the check")
    out = tmp_path / "r"
    build_report(ReportRequest(storage=str(db), out=out, formats=("html",)))
    proc = subprocess.run(
        [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--no-first-run",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--enable-logging=stderr",
            "--v=0",
            "--dump-dom",
            (out / "report.html").as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Table I: trot" in proc.stdout and "Table II: pronk" in proc.stdout
    assert proc.stdout.count("CPG parameters: hand-tuned against optimized") == 2
    assert proc.stdout.count("Evaluated candidates: the 5 best") == 2 and "Swing duration (s)" in proc.stdout
    assert proc.stdout.count("Speed (m/s): paper") == 1 and proc.stdout.count("Mean R: sim / paper") == 2
    assert proc.stdout.count("<img") == 7 + 4  # 3 trot + 4 pronk figures, 2 clips per study
    assert proc.stdout.count('src="data:image/gif;base64,') == 4
    assert "Uncaught" not in proc.stderr and "Failed to load resource" not in proc.stderr


def test_bad_input_to_report(db: Path, tmp_path: Path) -> None:
    with pytest.raises(StudyError, match="no study 'walk'"):
        build_report(ReportRequest(storage=str(db), studies=("walk",), out=tmp_path / "r"))
    with pytest.raises(UnknownNameError, match="unknown format 'pdf'"):
        ReportRequest(formats=("pdf",))
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="cannot write the report"):
        build_report(ReportRequest(storage=str(db), out=blocker / "r", figures=False))
    optuna.create_study(study_name="empty", storage=f"sqlite:///{db}").set_user_attr("bertctl_gait", "trot")
    with pytest.raises(StudyError, match="no finished trial"):
        build_report(ReportRequest(storage=str(db), studies=("empty",), out=tmp_path / "r"))
    with pytest.raises(StorageError):
        build_report(ReportRequest(storage=str(tmp_path / "none.db"), out=tmp_path / "r"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["report", "--study", "walk"], "no study 'walk'"),
        (["report", "--format", "pdf"], "unknown format 'pdf'"),
        (["report", "--out", "/proc/forbidden/r"], "cannot write the report"),
        (["trials", "--study", "trot", "--top", "0"], "--top must be at least 1"),
        (["trials"], "several studies"),
    ],
)
def test_bad_input_exits_2_with_one_line(db: Path, args: list[str], message: str) -> None:
    proc = subprocess.run(bertctl_command(*args, "--storage", str(db)), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_studies_and_trials_list_what_is_stored(db: Path) -> None:
    proc = subprocess.run(
        bertctl_command("studies", "--storage", str(db), "--json"), capture_output=True, text=True, timeout=60
    )
    studies = {s["study"]: s for s in json.loads(proc.stdout)}
    assert studies["trot"]["complete"] == 4 and studies["trot"]["episodes"] == 3 * 2
    assert studies["pronk"]["gait"] == "pronk"
    proc = subprocess.run(
        bertctl_command("trials", "--storage", str(db), "--study", "trot", "--top", "2", "--json"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    rows = json.loads(proc.stdout)
    assert len(rows) == 2 and rows[0]["value"] >= rows[1]["value"]
    assert {"speed_mps", "mean_ratio", "termination"} <= rows[0].keys()
    assert set(rows[0]["params"]) == {
        "ground_clearance_m",
        "ground_penetration_m",
        "step_length_m",
        "omega_swing_radps",
        "omega_stance_radps",
    }


def test_numbers_are_shown_with_three_significant_digits_and_ratios_have_intervals() -> None:
    from bertctl.core.stats import bootstrap_ratio, significant

    shown = [significant(v) for v in (0.0273, 29.14, 1234.5, 1.234e-5, 0.14, float("nan"), None, 3)]
    assert shown == ["0.0273", "29.1", "1234", "1.23e-05", "0.140", "—", "—", "3"]
    ratio = bootstrap_ratio([2.0, 2.2, 2.1], [1.0, 1.1, 0.9])
    assert ratio.mean == pytest.approx(2.1) and ratio.low < ratio.mean < ratio.high and ratio.n == 3
    assert bootstrap_ratio([], [1.0]).n == 0


def test_contact_chatter_is_debounced() -> None:
    import numpy as np

    from bertctl.report.plots import debounced

    mask = np.array([1, 1, 1, 0, 1, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1], dtype=bool)
    out = debounced(mask, min_samples=2)
    assert out.tolist() == [1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1]
