"""A run folder's own description, ``config.json``, and the end of a finished run's replay buffer.

``config.json`` is the run's configuration as in its row (``config_json``: the CPG's
parameters, the env's id and constructor arguments, the preset, the seed, the software
versions) plus the files of the run's last checkpoint, named relative to the folder, so that the
folder alone, copied anywhere, rebuilds the run's policy and env (``bertctl.rl.load_run``). It
is rewritten (atomically) after each checkpoint, once the row points at the new files.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import sqlalchemy as sa

from bertctl.core.atomic_file import atomic_write
from bertctl.study.schema import RlRun
from bertctl.study.storage import session_scope

__all__ = ["CONFIG_FILE", "drop_replay_buffer", "folder_config", "write_folder_config"]

CONFIG_FILE = "config.json"


def folder_config(run: RlRun) -> dict[str, Any]:
    """The run folder's ``config.json``: the row's configuration, the run's id, and its last
    checkpoint's ``model`` and ``replay_buffer`` file names (None before the first checkpoint,
    and ``replay_buffer`` None once a finished run's buffer is deleted)."""
    return {
        **run.config,
        "run_id": run.id,
        "checkpoint_step": run.checkpoint_step or 0,
        "model": Path(run.model_path).name if run.model_path else None,
        "replay_buffer": Path(run.replay_buffer_path).name if run.replay_buffer_path else None,
    }


def write_folder_config(run: RlRun) -> Path:
    """Write ``folder_config(run)`` to the run folder's ``config.json`` (atomically)."""
    text = json.dumps(folder_config(run), indent=2).encode()
    return atomic_write(Path(run.run_dir) / CONFIG_FILE, lambda handle: handle.write(text))


def drop_replay_buffer(engine: sa.Engine, run_id: int) -> Path | None:
    """Delete a finished run's replay buffer: the row stops pointing at it (``replay_buffer_path``
    NULL, committed first, so the row never names a missing file), then the file goes and
    ``config.json`` is rewritten. Returns the deleted file (None if the run had none)."""
    with session_scope(engine) as session:
        run = session.get(RlRun, run_id)
        path = Path(run.replay_buffer_path) if run.replay_buffer_path else None
        run.replay_buffer_path = None
        session.flush()
        session.expunge(run)
    if path is not None:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    write_folder_config(run)
    return path
