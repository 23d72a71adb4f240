"""Analysis: every Table I/II number on both engines beside the paper's.

For each engine and gait, ``bertctl report`` runs on a copy of the held-out study (its tables'
``tables.json``: each cell's mean and 95% interval as the report shows it); the cells are put side
by side with the paper's value, each engine's sim / paper, and MuJoCo / PyBullet.

Run: .venv/bin/python research/engine_tables.py \
         --study pybullet:trot=PB_TROT.db --study pybullet:pronk=PB_PRONK.db \
         --study mujoco:trot=MJ_TROT.db --study mujoco:pronk=MJ_PRONK.db \
         --out research/results/engine-tables
     (writes engine-tables.json and engine-tables.md)
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ENGINES = ("pybullet", "mujoco")


def report_tables(db: Path, gait: str) -> dict[str, Any]:
    """The report's table of ``gait``'s study in ``db`` (run on a copy: the study is only read)."""
    folder = Path(tempfile.mkdtemp(prefix="bertctl-engine-tables-"))
    copy = folder / db.name
    shutil.copy(db, copy)
    runs = db.with_suffix(".runs")
    if runs.is_dir():
        shutil.copytree(runs, copy.with_suffix(".runs"))
    command = [sys.executable, "-m", "bertctl", "report", "--storage", str(copy), "--study", gait]
    subprocess.run([*command, "--out", str(folder / "report"), "--no-figures"], check=True, capture_output=True)
    (table,) = json.loads((folder / "report" / "tables.json").read_text())
    return table


def _fmt(cell: dict[str, Any] | None) -> str:
    if cell and "count" in cell:  # a count (falls) out of episodes
        return f"{cell['count']} of {cell['episodes']}" if cell.get("episodes") else "—"
    if not cell or cell.get("mean") is None:
        return "—"
    low, high = cell.get("low"), cell.get("high")
    interval = f" [{low:.3g}, {high:.3g}]" if low is not None and high is not None else ""
    return f"{cell['mean']:.3g}{interval}"


def merged_rows(tables: dict[tuple[str, str], dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (gait, row, column) any engine's table has: the paper's value and each engine's cell."""
    rows = []
    for gait in ("trot", "pronk"):
        shown = [tables[(e, gait)] for e in ENGINES if (e, gait) in tables]
        if not shown:
            continue
        for row in shown[0]["rows"]:
            for column in shown[0]["columns"]:
                paper = (shown[0].get("paper", {}).get(row, {}) or {}).get(column)
                cells = {e: tables[(e, gait)]["cells"].get(row, {}).get(column) for e in ENGINES if (e, gait) in tables}
                if paper is None and all(
                    not c or (c.get("mean") is None and not c.get("episodes")) for c in cells.values()
                ):
                    continue
                rows.append({"gait": gait, "row": row, "column": column, "paper": paper, **cells})
    return rows


def _shown(cell: dict[str, Any] | None) -> bool:
    return bool(cell) and (cell.get("mean") is not None or bool(cell.get("episodes")))


def _ratio(a: dict[str, Any] | None, b: dict[str, Any] | None) -> str:
    if not a or not b or "count" in a or a.get("mean") in (None, 0) or b.get("mean") is None:
        return "—"
    return f"{b['mean'] / a['mean']:.2f}"


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| gait | row | column | paper (robot) | PyBullet | MuJoCo | MuJoCo / PyBullet |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        paper = r["paper"]["value"] if r["paper"] else "—"
        lines.append(
            f"| {r['gait']} | {r['row']} | {r['column']} | {paper} | {_fmt(r.get('pybullet'))} | "
            f"{_fmt(r.get('mujoco'))} | {_ratio(r.get('pybullet'), r.get('mujoco'))} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", action="append", required=True, help="ENGINE:GAIT=STUDY.db (the study named GAIT)")
    parser.add_argument("--out", type=Path, required=True, help="the path stem of the .json and .md written")
    args = parser.parse_args()
    tables, sources = {}, {}
    for spec in args.study:
        key, db = spec.split("=", 1)
        engine, gait = key.split(":", 1)
        tables[(engine, gait)] = report_tables(Path(db), gait)
        sources[key] = db
    rows = merged_rows(tables)
    args.out.with_suffix(".json").write_text(json.dumps({"sources": sources, "rows": rows}, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(markdown(rows))
    print(markdown(rows))


if __name__ == "__main__":
    main()
