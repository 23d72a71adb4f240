"""The paper's numbers beside ours: the data file, its checks, the ratios, and where the report
shows them (tables.json, tables.csv, summary.json, Markdown); the velocity figure's signed peaks."""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import optuna
import pytest
import sqlalchemy as sa
from sqlalchemy.orm import Session

from bertctl.core.paths import project_root
from bertctl.core.stats import Estimate
from bertctl.errors import ConfigError
from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.report.build import ReportRequest, build_report
from bertctl.report.history import Finished, trials_to_match
from bertctl.report.paper import (
    HISTORY_COLUMN,
    TRIALS_TO_MATCH,
    PaperValue,
    attach_paper,
    comparison_table,
    load_paper_results,
    paper_results_path,
    sim_over_paper,
)
from bertctl.report.paper_tables import PRONK_ROWS, TROT_ROWS, Cell, build_table, column_names, render_tables
from bertctl.study.schema import Episode

TEX_NAME = "elastic-quadruped-paper.tex"


# -- the data file --------------------------------------------------------------------------------
def test_every_cell_of_tables_i_and_ii_has_the_papers_value() -> None:
    results = load_paper_results()
    for gait, rows in (("trot", TROT_ROWS), ("pronk", PRONK_ROWS)):
        for row in rows:
            for column in column_names(gait):
                assert results.get(gait, row, column) is not None, (gait, row, column)
    assert results.get("pronk", "Speed (m/s)", "RL") is None  # Table II has no RL-alone column
    assert results.get("trot", TRIALS_TO_MATCH, HISTORY_COLUMN).value == 30
    # Table II's columns in the .tex: CPG hand-tuned, CPG optimized, CPG+RL hand-tuned, CPG+RL optimized
    r = [results.get("pronk", "Mean R", c).value for c in column_names("pronk")]
    assert column_names("pronk")[0] == "CPG hand-tuned" and r == [2.9, 3.3, 3.2, 3.5]
    assert results.get("pronk", "Mean reward", "CPG+RL optimized").value == 1600  # the row is in 10^3
    assert results.stiffness_nm_per_rad == 2.75


def _tex() -> Path | None:
    for root in (project_root(), project_root().parent):
        path = root / "shared" / "paper" / TEX_NAME
        if path.is_file():
            return path
    return None


def test_every_value_is_read_from_the_tex_line_it_names() -> None:
    tex = _tex()
    if tex is None:
        pytest.skip(f"the paper's source (shared/paper/{TEX_NAME}) is not beside this checkout")
    lines = tex.read_text(encoding="utf-8").splitlines()
    results = load_paper_results()
    for value in results.values.values():
        line = lines[value.tex_line - 1]
        assert value.tex_text in line, (value, line)
        number = value.tex_text.split()[0]
        if number.replace(".", "").isdigit() and value.episodes is None:
            scale = 1000 if value.row == "Mean reward" else 1  # Table II: reward in 10^3
            assert float(number) * scale == pytest.approx(value.value), value
    assert "2.75" in lines[results.stiffness_tex_line - 1]


_GOOD = """
[robot]
stiffness_nm_per_rad = 2.75
tex_line = 223

[[result]]
table = "Table I"
gait = "trot"
row = "Speed (m/s)"
column = "RL"
value = 0.14
tex_line = 469
tex_text = "0.14"
"""


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t + "colour = 1\n", "unknown key 'colour'"),
        (lambda t: t.replace('tex_text = "0.14"\n', ""), "missing key 'tex_text'"),
        (lambda t: t.replace("value = 0.14", 'value = "0.14"'), "value has the wrong type"),
        (lambda t: t.replace("value = 0.14", "value = true"), "value has the wrong type"),
        (lambda t: t.replace("value = 0.14", "value = nan"), "value must be finite"),
        (lambda t: t.replace("value = 0.14", "value = -0.14"), "must not be negative"),
        (lambda t: t.replace("tex_line = 469", "tex_line = 0"), "tex_line must be positive"),
        (lambda t: t.replace('row = "Speed (m/s)"', 'row = "Speed"'), "unknown row 'Speed'"),
        (lambda t: t.replace('column = "RL"', 'column = "PPO"'), "unknown column 'PPO'"),
        (lambda t: t.replace('gait = "trot"', 'gait = "pronk"'), "Table I is about trot, not pronk"),
        (lambda t: t.replace('"Table I"', '"Table III"'), "unknown table 'Table III'"),
        (lambda t: t + t[t.index("[[result]]") :], "given twice"),
        (lambda t: t.replace("[robot]\nstiffness_nm_per_rad = 2.75\n", "[robot]\n"), "missing key"),
        (lambda t: t.replace("[robot]", "[robots]"), "unknown key 'robots'"),
        (lambda t: t[: t.index("[[result]]")], "no [[result]] entry"),
        (lambda t: t + "[[result\n", "not valid TOML"),
    ],
)
def test_a_bad_paper_file_is_refused(tmp_path: Path, edit: object, message: str) -> None:
    path = tmp_path / "results.toml"
    path.write_text(edit(_GOOD))  # type: ignore[operator]
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
        load_paper_results(path)


def test_a_failures_count_needs_its_episodes(tmp_path: Path) -> None:
    path = tmp_path / "results.toml"
    count = _GOOD.replace('"Table I"', '"Table II"').replace('gait = "trot"', 'gait = "pronk"')
    count = count.replace('row = "Speed (m/s)"', 'row = "Failures"').replace(
        'column = "RL"', 'column = "CPG optimized"'
    )
    path.write_text(count)
    with pytest.raises(ConfigError, match="needs episodes"):
        load_paper_results(path)
    path.write_text(count.replace("value = 0.14", "value = 1\nepisodes = 5"))
    assert load_paper_results(path).get("pronk", "Failures", "CPG optimized").episodes == 5
    with pytest.raises(ConfigError, match="cannot read the paper's results"):
        load_paper_results(tmp_path / "none.toml")
    assert paper_results_path().is_file()


# -- ratios -------------------------------------------------------------------------------------
def _paper(value: float, episodes: int | None = None) -> PaperValue:
    return PaperValue("Table I", "trot", "Speed (m/s)", "RL", value, 469, "x", episodes=episodes)


def test_sim_over_paper_is_our_mean_and_interval_over_the_papers_value() -> None:
    cell = Cell(estimate=Estimate(0.13, 0.12, 0.14, 5), episodes=5)
    ratio = sim_over_paper(cell, _paper(0.26))
    assert ratio == pytest.approx({"mean": 0.5, "low": 12 / 26, "high": 14 / 26})
    assert sim_over_paper(Cell(count=2, episodes=10), _paper(1, episodes=5)) == {"mean": 1.0, "low": None, "high": None}
    assert sim_over_paper(Cell(count=0, episodes=5), _paper(0, episodes=5)) is None  # 0 / 0
    assert sim_over_paper(Cell(estimate=Estimate(math.nan, math.nan, math.nan, 0)), _paper(0.26)) is None
    assert sim_over_paper(Cell(), _paper(0.26)) is None


def test_rows_on_our_own_scale_show_the_papers_value_without_a_ratio() -> None:
    """Table II's reward and cost rows are sums weighted by our w1-w3, which the paper does not
    give: a ratio there would measure our weights, not the model."""
    results = load_paper_results()
    for row in ("Mean reward", "Drift cost", "Angular vel. cost"):
        for column in column_names("pronk"):
            assert "weight" in results.get("pronk", row, column).no_ratio
    for row in ("Max height (cm)", "Mean R", "Failures"):
        assert not results.get("pronk", row, "CPG hand-tuned").no_ratio
    cell = Cell(estimate=Estimate(1387.0, 1300.0, 1450.0, 5), episodes=5)
    paper = results.get("pronk", "Mean reward", "CPG hand-tuned")
    assert sim_over_paper(cell, paper) is None
    assert sim_over_paper(cell, replace(paper, no_ratio="")) == pytest.approx({"mean": 1.387, "low": 1.3, "high": 1.45})


def test_a_table_without_a_counterpart_in_the_paper_stays_empty() -> None:
    table = build_table("hop", "hop", [], None)  # a gait the paper did not run: Table II's layout
    attach_paper(table, load_paper_results())
    assert table.paper == {} and comparison_table(table, load_paper_results()) is None
    data = json.loads(render_tables([table], "json"))[0]
    assert all(v is None for row in data["paper"].values() for v in row.values())
    records = list(csv.DictReader(io.StringIO(render_tables([table], "csv"))))
    assert records and all(r["paper"] == "" and r["sim_over_paper"] == "" for r in records)


# -- trials to match hand-tuned -------------------------------------------------------------------
def test_trials_to_match_counts_finished_trials_without_the_baseline() -> None:
    trials = [Finished(0, 0.15, True), Finished(1, 0.10, False), Finished(3, 0.14, False), Finished(4, 0.2, False)]
    match = trials_to_match(trials, 0.15)
    assert (match.trials, match.trial_number, match.finished) == (3, 4, 3)
    assert trials_to_match(trials, 0.3).trials is None and trials_to_match(trials, 0.3).finished == 3
    assert trials_to_match(trials, None).level is None
    assert trials_to_match(list(reversed(trials)), 0.14).trial_number == 3  # in number order


# -- in the report --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def study_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    db = tmp_path_factory.mktemp("paper") / "bertctl.db"
    optimize(OptimizeRequest(gait="trot", trials=5, storage=str(db), seed=2, backend="fake"))
    evaluate(EvaluateRequest(storage=str(db), study="trot", top=1, episodes=2, backend="fake"))
    optimize(OptimizeRequest(gait="pronk", trials=3, storage=str(db), seed=1, backend="fake"))
    evaluate(EvaluateRequest(storage=str(db), study="pronk", top=1, episodes=2, backend="fake"))
    return db


@pytest.fixture
def report(study_db: Path, tmp_path: Path) -> Path:
    db = tmp_path / "bertctl.db"
    shutil.copy(study_db, db)
    out = tmp_path / "r"
    build_report(ReportRequest(storage=str(db), out=out, formats=("json", "csv", "md"), figures=False))
    return out


def test_the_json_and_csv_tables_carry_the_papers_values_and_ratios(report: Path) -> None:
    results = load_paper_results()
    tables = {t["study"]: t for t in json.loads((report / "tables.json").read_text())}
    for study, table in tables.items():
        for row in table["rows"]:
            for column in table["columns"]:
                paper, cell = table["paper"][row][column], table["cells"][row][column]
                expected = results.get(study, row, column)
                assert paper["value"] == expected.value and paper["tex_line"] == expected.tex_line
                if expected.no_ratio:
                    assert paper["sim_over_paper"] is None and paper["no_ratio"] == expected.no_ratio
                elif cell.get("n"):
                    assert paper["sim_over_paper"]["mean"] == pytest.approx(cell["mean"] / expected.value)
                elif "count" not in cell:
                    assert paper["sim_over_paper"] is None  # no episodes of ours: no ratio, not 0
    records = list(csv.DictReader(io.StringIO((report / "tables.csv").read_text())))
    optimized = next(
        r for r in records if r["study"] == "trot" and r["row"] == "Speed (m/s)" and r["column"] == "CPG optimized"
    )
    assert float(optimized["paper"]) == 0.26 and optimized["paper_source"] == "Table I, tex line 469"
    assert float(optimized["sim_over_paper"]) == pytest.approx(float(optimized["mean"]) / 0.26)
    rl = next(r for r in records if r["study"] == "trot" and r["row"] == "Speed (m/s)" and r["column"] == "RL")
    assert rl["mean"] == "" and rl["sim_over_paper"] == "" and float(rl["paper"]) == 0.14


def _episodes(db: Path, study: str) -> list[Episode]:
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        rows = list(session.scalars(sa.select(Episode).where(Episode.study_name == study)))
        session.expunge_all()
    engine.dispose()
    return rows


def test_trials_to_match_is_reported_beside_the_papers_30(report: Path) -> None:
    db = report.parent / "bertctl.db"
    summaries = json.loads((report / "summary.json").read_text())
    comparison = next(s for s in summaries if s["study"] == "trot" and s["title"].startswith("Simulation against"))
    match = comparison["data"]["trials_to_match"]
    hand = [e.objective for e in _episodes(db, "trot") if e.candidate == "hand-tuned"]
    study = optuna.load_study(study_name="trot", storage=f"sqlite:///{db}")
    searched = sorted(
        (t for t in study.trials if t.value is not None and not t.user_attrs.get("baseline")), key=lambda t: t.number
    )
    reached = [i for i, t in enumerate(searched, start=1) if t.value >= np.mean(hand)]
    assert match["level"] == pytest.approx(np.mean(hand)) and match["level_source"] == "evaluated"
    assert match["trials"] == (reached[0] if reached else None) and match["finished"] == len(searched)
    assert match["paper"] == 30 and "tex line 446" in match["paper_source"]
    pronk = next(s for s in summaries if s["study"] == "pronk" and s["title"].startswith("Simulation against"))
    assert pronk["data"]["trials_to_match"]["paper"] is None  # the paper gives it for the trot only


def test_the_markdown_shows_paper_and_ratio_rows(report: Path) -> None:
    markdown = (report / "tables.md").read_text()
    assert (
        "Simulation against the paper's Table I" in markdown and "Simulation against the paper's Table II" in markdown
    )
    paper_row = next(line for line in markdown.splitlines() if line.startswith("| Speed (m/s): paper"))
    assert [c.strip() for c in paper_row.strip("|").split("|")][1:] == ["0.14", "0.15", "0.26", "0.19", "0.34"]
    r_row = next(line for line in markdown.splitlines() if line.startswith("| Mean R: paper") and "2.0 ± 0.3" in line)
    assert "1.4 ± 0.1" in r_row
    assert "Trials to match hand-tuned" in markdown and "about 30" in markdown


# -- the joint-vs-motor figure's signed peaks ---------------------------------------------------
def test_the_velocity_figure_marks_the_positive_peak() -> None:
    from bertctl.report.plots import joint_vs_motor_velocity

    t = np.linspace(0.0, 1.0, 101)
    # hip: a positive peak of 3 rad/s at 0.25 s, a negative one of -9 at 0.75 s; motor +2, then -5
    joint = np.stack([np.where(t < 0.5, 3.0, 9.0) * np.sin(2 * np.pi * t), np.sin(t)], axis=1)
    motor = np.stack([np.where(t < 0.5, 2.0, -5.0) * np.ones_like(t), np.ones_like(t)], axis=1)
    fig = joint_vs_motor_velocity(t, joint, motor, np.zeros_like(t), "test")
    ax = fig.axes[0]
    lines = {line.get_label(): line.get_xdata()[0] for line in ax.get_lines() if "peak" in line.get_label()}
    assert lines["time of max q̇ (positive peak)"] == pytest.approx(t[np.argmax(joint[:, 0])])
    assert lines["time of max q̇ (positive peak)"] != pytest.approx(t[np.argmax(np.abs(joint[:, 0]))])
    positive = np.max(joint[:, 0]) / np.max(motor[:, 0])  # 3 / 2 from the signed peaks, not 9 / 5
    assert positive == pytest.approx(1.5)
    assert f"R = {positive:.2f}" in ax.get_title()
