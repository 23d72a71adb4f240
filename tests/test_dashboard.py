"""optuna-dashboard opens a bertctl study database unchanged, bertctl's own tables beside Optuna's."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import pytest

from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize

# A study made on the fake robot: what matters is the database, not the robot.


def _get(app: object, path: str) -> tuple[str, dict]:
    environ = {
        "REQUEST_METHOD": "GET",
        "PATH_INFO": path,
        "QUERY_STRING": "",
        "wsgi.input": io.BytesIO(),
        "wsgi.errors": sys.stderr,
        "SERVER_NAME": "localhost",
        "SERVER_PORT": "80",
        "wsgi.url_scheme": "http",
    }
    status: list[str] = []
    body = b"".join(app(environ, lambda s, headers, exc_info=None: status.append(s)))  # type: ignore[operator]
    return status[0], json.loads(body)


def test_dashboard_lists_the_study_and_its_trials(tmp_path: Path) -> None:
    dashboard = pytest.importorskip("optuna_dashboard")
    db = tmp_path / "bertctl.db"
    optimize(OptimizeRequest(gait="pronk", trials=3, storage=str(db), backend="fake"))
    evaluate(EvaluateRequest(storage=str(db), top=1, episodes=1, backend="fake"))  # adds bertctl_episodes to the file
    app = dashboard.wsgi(f"sqlite:///{db}")
    status, studies = _get(app, "/api/studies")
    assert status.startswith("200")
    (summary,) = studies["study_summaries"]
    assert summary["study_name"] == "pronk"
    status, study = _get(app, f"/api/studies/{summary['study_id']}")
    assert status.startswith("200")
    assert len(study["trials"]) == 3
    attrs = {a["key"] for a in study["trials"][0]["user_attrs"]}
    assert {"reward", "reward_terms", "mean_ratio", "baseline"} <= attrs
    assert study["objective_names"] == ["pronk_reward"]  # the study's metric name labels the value
    assert [a["key"] for a in summary["user_attrs"]] == ["bertctl_gait"]  # no study file in the list
