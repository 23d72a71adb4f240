"""The CLI starts light and its help tells the truth: ``import bertctl.cli`` and every command's
``--help`` load none of the heavy libraries (issue 26: they cost 0.8-1.4 s of every command), and
each default the help shows is the one the library runs with."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from typing import Any

import pytest
import typer

from bertctl import defaults
from bertctl.cli.app import app
from tests.conftest import run_cli

HEAVY = ("numpy", "sqlalchemy", "optuna", "pybullet", "torch", "gymnasium", "matplotlib", "stable_baselines3")

_LOADED = """
import json, sys
{before}
print(json.dumps(sorted({{name.split(".")[0] for name in sys.modules}})))
"""


def _loaded_after(code: str) -> set[str]:
    """The top-level packages a fresh interpreter holds after running ``code``."""
    proc = subprocess.run(
        [sys.executable, "-c", _LOADED.format(before=code)], capture_output=True, text=True, timeout=120, check=True
    )
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def test_importing_the_cli_loads_no_heavy_library() -> None:
    loaded = _loaded_after("import bertctl.cli")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_the_version_is_looked_up_only_when_asked() -> None:
    """importlib.metadata takes 0.07-0.09 s to import: ``bertctl --help`` does not need it."""
    code = (
        "import sys, bertctl.cli\n"
        "before = 'importlib.metadata' in sys.modules\n"
        "import bertctl\n"
        "print(before, bool(bertctl.__version__), 'importlib.metadata' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert proc.stdout.split() == ["False", "True", "True"]


def test_no_commands_help_loads_a_heavy_library() -> None:
    """``bertctl --help`` and ``bertctl COMMAND --help`` for every command, in one interpreter."""
    names = list(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
    code = (
        "import contextlib, io, typer\n"
        "from bertctl.cli.app import app\n"
        "command = typer.main.get_command(app)\n"
        f"for args in [[], *([name] for name in {names!r})]:\n"
        "    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "        command.main(args=[*args, '--help'], prog_name='bertctl')\n"
    )
    loaded = _loaded_after(code)
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_the_heavy_names_are_installed_modules() -> None:
    """The checks above would pass on a misspelt name: each one is a module that can be imported."""
    import importlib.util

    assert all(importlib.util.find_spec(name) is not None for name in HEAVY)


# -- help and code agree ------------------------------------------------------------------------
def _option_defaults(name: str) -> dict[str, Any]:
    """Command ``name``'s parameters and their defaults, as its help shows them."""
    sub = typer.main.get_command(app).commands[name]  # type: ignore[attr-defined]
    return {param.name: param.default for param in sub.params}


def _field_defaults(request: type) -> dict[str, Any]:
    found = {}
    for field in dataclasses.fields(request):
        if field.default is not dataclasses.MISSING:
            found[field.name] = field.default
        elif field.default_factory is not dataclasses.MISSING:
            found[field.name] = field.default_factory()
    return found


def _requests() -> dict[str, list[tuple[type | object, dict[str, str]]]]:
    """Per command: the library request (or request value) its options fill, option -> field."""
    from bertctl.calibrate import CalibrateRequest
    from bertctl.optimize import EvaluateRequest, OptimizeRequest
    from bertctl.pipeline import DEMO, PipelineRequest
    from bertctl.report import ReportRequest
    from bertctl.rl import TrainRequest
    from bertctl.robot import SimulationRequest
    from bertctl.testing import StubSettings

    train = {f: f for f in ("steps", "eval_episodes", "checkpoint_every", "control_hz", "pushes", "device")}
    train |= {"learner": "learner", "keep_replay_buffer": "keep_replay_buffer"}
    return {
        "simulate": [(SimulationRequest, {"seconds": "seconds", "deterministic": "deterministic"})],
        "optimize": [(OptimizeRequest, {f: f for f in ("sampler", "seed", "n_jobs", "backend")})],
        "evaluate": [(EvaluateRequest, {f: f for f in ("top", "episodes", "backend")})],
        "calibrate": [(CalibrateRequest, {f: f for f in ("trials", "n_jobs", "sampler")})],
        "train-residual": [(TrainRequest, {**train, "cpg": "cpg", "residual_scale_m": "residual_scale_m"})],
        "train-scratch": [(TrainRequest, train)],
        "report": [(ReportRequest, {"out": "out"})],
        "demo": [(DEMO, {f: f for f in ("trials", "episodes", "rl_steps", "rl_preset", "seed", "out")})],
        "reproduce": [
            (PipelineRequest, {f: f for f in ("n_jobs", "seed", "rl_preset", "out")}),
            (TrainRequest, {"rl_steps": "steps"}),  # the paper's residual budget
        ],
        "driver-stub": [(StubSettings, {f: f for f in ("host", "port", "allow_remote", "realtime")})],
    }


def test_every_default_the_help_shows_is_the_one_the_library_runs_with() -> None:
    for name, requests in _requests().items():
        shown = _option_defaults(name)
        for request, fields in requests:
            runs = _field_defaults(request) if isinstance(request, type) else dataclasses.asdict(request)
            for option, field in fields.items():
                assert shown[option] == runs[field], (name, option)
    from bertctl.testing import StubSettings

    assert _option_defaults("driver-stub")["watchdog_ms"] == round(StubSettings.watchdog_s * 1000)


def test_the_model_help_names_the_model_a_command_runs_on() -> None:
    """``simulate --help`` said "Default: nominal" while simulate ran on ``calibrated``."""
    from bertctl.core.model import load_model

    runs_on = load_model().name
    assert runs_on == defaults.MODEL
    command = typer.main.get_command(app)
    with_model = 0
    for name, sub in command.commands.items():  # type: ignore[attr-defined]
        for param in sub.params:
            if param.name == "model":
                with_model += 1
                assert f"Default: {runs_on}," in param.help, name
    assert with_model >= 8  # every command that runs trials


@pytest.mark.sim
def test_simulates_table_names_the_model_it_ran_on(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capfd, "simulate", "trot", "--seconds", "0.2")
    assert code == 0
    row = next(line for line in out.splitlines() if "robot model" in line)
    assert defaults.MODEL in row
    code, out, _ = run_cli(capfd, "simulate", "trot", "--seconds", "0.2", "--model", "nominal", "--stiffness", "rigid")
    assert code == 0
    row = next(line for line in out.splitlines() if "robot model" in line)
    assert "nominal, rigid joints" in row
