"""``report.html``: one self-contained page (no script, no external resource) with every study's
tables (Tables I/II, and each beside the paper's values), its figures as base64 PNGs, its clips as
base64 GIFs and its provenance."""

from __future__ import annotations

import base64
import datetime as dt
import json
from collections.abc import Sequence
from typing import Any

from bertctl import __version__

__all__ = ["RL_NOTE", "command_history", "html_page"]

# Under a table with a CPG+RL arm beside its CPG: why the residual adds little speed here (the
# demo's last lines point to it).
RL_NOTE = (
    "CPG+RL against its CPG: the residual policy starts at zero (the CPG alone) and may move each "
    "foot by a few millimetres. On this model an optimized CPG's motors sit at their 4 rad/s "
    "velocity cap most of the time, which leaves a residual little speed to add; a short RL stage "
    "(the demo's) may also end below its CPG. The paper trained about 100k steps "
    "(bertctl train-residual --steps 100000); docs/results.md has the measurements."
)

_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>bertctl report</title>
<style>
body { font-family: sans-serif; margin: 2em auto; max-width: 1100px; color: #222; padding: 0 1em; }
table.results { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
table.results th, table.results td { border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: right; }
table.results td:first-child, table.results th:first-child { text-align: left; }
table.results th { background: #f0f2f5; }
.note { color: #666; font-size: 0.9em; margin: 0.2em 0; }
figure { margin: 1em 0; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #444; font-size: 0.9em; max-width: 800px; }
.clips { display: flex; flex-wrap: wrap; gap: 1em; }
.clips figure { margin: 0; width: {{ clip_width_px }}px; }
.clips img { width: {{ clip_width_px }}px; height: {{ clip_height_px }}px; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.8em; }
</style></head><body>
<h1>bertctl report</h1>
<p>Generated {{ generated }} by bertctl {{ version }} from <code>{{ storage }}</code>.
Each cell: mean [95% bootstrap interval] (number of evaluation episodes), from stored episodes only;
an RL arm of several seeds: IQM over its seeds [95% stratified-bootstrap interval] (seeds finished, and
"partial" while fewer finished than started), each seed scored by its mean over its episodes;
three significant digits.</p>
{% for study in studies %}
<h2>Study {{ study.name }} ({{ study.gait }})</h2>
{{ study.summary_html | safe }}
{% if study.clips %}<h3>Clips</h3>
<div class="clips">{% for caption, clip in study.clips %}
<figure><img alt="{{ caption }}" src="data:image/gif;base64,{{ clip }}"><figcaption>{{ caption }}</figcaption></figure>
{% endfor %}</div>{% endif %}
{{ study.table_html | safe }}
{% if study.rl_note %}<p class="note">{{ study.rl_note }}</p>{% endif %}
{{ study.comparison_html | safe }}
{% for caption, image in study.figures %}
<figure><img alt="{{ caption }}" src="data:image/png;base64,{{ image }}"><figcaption>{{ caption }}</figcaption></figure>
{% endfor %}
<h3>Provenance</h3>
<ul>{% for run in study.invocations %}<li><code>{{ run.command_line }}</code> (bertctl {{ run.bertctl_version }},
{{ run.started_at }}{% if run.last_at %}; last {{ run.last_at }}{% endif %})</li>{% endfor %}</ul>
<details><summary>Configuration</summary><pre>{{ study.config }}</pre></details>
{% endfor %}
</body></html>
"""


def html_page(studies: Sequence[Any], media: dict[str, list[Any]], storage: str) -> str:
    """The page of ``studies`` (the report's loaded study data) with their ``media`` (study ->
    ``Medium`` list: figures with a PNG path, clips with GIF bytes), read from ``storage``."""
    import jinja2

    from bertctl.report.candidates import render_summaries
    from bertctl.report.paper_tables import render_tables
    from bertctl.study.metadata import study_config, study_invocations

    def encoded(data: bytes) -> str:
        return base64.b64encode(data).decode()

    from bertctl.report.clips import CLIP_CAMERA

    template = jinja2.Environment(autoescape=True).from_string(_HTML)
    return template.render(
        clip_width_px=CLIP_CAMERA.width_px,
        clip_height_px=CLIP_CAMERA.height_px,
        generated=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        version=__version__,
        storage=storage,
        studies=[
            {
                "name": s.name,
                "gait": s.gait.name,
                "summary_html": render_summaries(s.summaries, "html"),
                "table_html": render_tables(s.tables, "html"),
                "comparison_html": render_summaries([s.comparison], "html") if s.comparison else "",
                "figures": [(m.caption, encoded(m.path.read_bytes())) for m in media.get(s.name, []) if m.path],
                "clips": [(m.caption, encoded(m.gif)) for m in media.get(s.name, []) if m.gif],
                "rl_note": RL_NOTE if any(t.speed_vs_cpg for t in s.tables) else "",
                "invocations": command_history(study_invocations(s.study)),
                "config": json.dumps(study_config(s.study), indent=1),
            }
            for s in studies
        ],
    )


def command_history(invocations: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each command line that wrote to a study once, in the order first run, with the bertctl
    version and time of its first run and, where it ran again (``demo`` writes through optimize,
    evaluate and train), the time of its last (``last_at``, else None)."""
    first: dict[str, dict[str, Any]] = {}
    for invocation in invocations:
        line = invocation.get("command_line", "")
        if line in first:
            first[line]["last_at"] = invocation.get("started_at")
        else:
            first[line] = {**invocation, "last_at": None}
    return list(first.values())
