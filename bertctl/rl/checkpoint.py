"""A run's checkpoint on disk: ``model-<step>.zip`` and ``replay_buffer-<step>.pkl``, written and read back.

``save_checkpoint`` writes the pair (each file atomically); ``load_model`` and
``load_replay_buffer`` read them back for ``train-residual --resume``, ``evaluate --run`` and
``load_run``. Every learner (``bertctl.rl.learners``: sb3-contrib's or SBX's TQC and CrossQ)
writes SB3's zip format; ``load_model`` loads it with the learner the caller names (the run's),
or, given none, the one the file's ``data`` records. A file that is missing, empty, truncated,
overwritten or not SB3's becomes one ``ConfigError`` (``StudyError`` where it is a stored run's)
that names the file once and says what to do, never a traceback. The files are handed to SB3
open, not by name: given a name, SB3 also tries it with ``.zip`` or ``.pkl`` appended, and its
errors then name a file that never existed (``model-200.zip.zip``).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import zipfile
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from bertctl.core.atomic_file import atomic_write
from bertctl.errors import ConfigError, StudyError

__all__ = ["load_model", "load_replay_buffer", "remove_stale_checkpoints", "save_checkpoint"]

# What SB3 raises on a file that is not what it wrote: its zip, JSON and torch readers and
# pickle fail in these ways (an assert where the zip lacks its entries or the pickle is not a
# replay buffer). Anything else is a bug, and is let through.
_UNREADABLE: tuple[type[BaseException], ...] = (
    AssertionError,
    AttributeError,
    EOFError,
    ImportError,
    IndexError,
    KeyError,
    RuntimeError,
    TypeError,
    ValueError,
    pickle.UnpicklingError,
    zipfile.BadZipFile,
    zlib.error,
)
# SB3's model archive holds its class parameters (JSON) and, for torch learners, the policy's
# weights (an SBX model's are pickled inside ``data``)
_DATA_ENTRY = "data"
_TORCH_ENTRIES = (_DATA_ENTRY, "policy.pth")


def save_checkpoint(model: Any, run_dir: Path) -> tuple[Path, Path]:
    """Write ``model-<step>.zip`` and ``replay_buffer-<step>.pkl`` (each atomically). The row
    pointing at them is the commit point: until it is updated, the previous pair stays the
    checkpoint, so a crash in between never pairs a model with another step's buffer."""
    step = model.num_timesteps
    model_path = atomic_write(run_dir / f"model-{step}.zip", model.save)
    buffer_path = atomic_write(run_dir / f"replay_buffer-{step}.pkl", model.save_replay_buffer)
    return model_path, buffer_path


def remove_stale_checkpoints(run_dir: Path, keep: set[Path]) -> None:
    """Delete the checkpoint files the row no longer points at."""
    for pattern in ("model-*.zip", "replay_buffer-*.pkl"):
        for path in run_dir.glob(pattern):
            if path not in keep:
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()


def load_model(
    path: Path,
    label: str,
    advice: str,
    *,
    learner: str | None = None,
    error: type[ConfigError] = StudyError,
    fits: Any = None,
    **load_kwargs: Any,
) -> Any:
    """The model saved in ``path`` (``<learner's class>.load(file, **load_kwargs)``: ``env``,
    ``device``, ...).

    Args:
        path: the model file.
        label: what it is, for the message (``run 3's model``).
        advice: what the user can do about a broken file (``restore it, or start a new run``).
        learner: the learner that wrote it (``bertctl.rl.learners``; a run's
            ``learner_of_config(run.config)``); None: the one the file records.
        error: the error to raise (``StudyError`` for a stored run's file).
        fits: an env whose observation and action spaces the model must have (a model loaded
            with ``env=`` is checked by SB3 itself).

    Raises:
        ConfigError (``error``): ``"<label> <path> <what is wrong>; <advice>"``: the file is
            missing or unreadable, empty, not a zip file, a damaged one, a zip file that is not
            an SB3 model (or a truncated one: SB3's weights are zip files inside it), a model
            of another learner than ``learner`` (or, with None, of none bertctl knows), one its
            learner cannot load, or one of another env's spaces.
        UnknownNameError: ``learner`` is no learner's name.
    """
    from bertctl.rl.learners import get_learner, learner_of_archive

    def fault(problem: str) -> ConfigError:
        return error(f"{label} {path} {problem}; {advice}")

    expected = get_learner(learner) if learner is not None else None
    with _opened(path, fault) as handle:
        _check_archive(handle, fault)
        written_by = learner_of_archive(handle)
        if written_by is None:
            wanted = f"a {expected.name} model" if expected else "a model of a bertctl learner"
            raise fault(f"holds another algorithm's model (not {wanted})")
        if expected is not None and written_by != expected.name:
            raise fault(f"holds a {written_by} model, not {expected.name}'s")
        found = get_learner(written_by)
        _check_entries(handle, fault, () if found.is_jax else _TORCH_ENTRIES[1:])
        cls = found.algorithm_class()
        try:
            model = cls.load(handle, **load_kwargs)
        except _UNREADABLE as exc:
            raise fault(f"cannot be loaded as a {found.name} model ({_reason(exc)})") from None
    if fits is not None and _spaces(model) != _spaces(fits):
        raise fault(
            f"is another env's model (observations {model.observation_space.shape}, actions "
            f"{model.action_space.shape}; this run's env has {fits.observation_space.shape}, {fits.action_space.shape})"
        )
    return model


def load_replay_buffer(
    model: Any, path: Path, label: str, advice: str, *, error: type[ConfigError] = StudyError
) -> None:
    """Load the replay buffer saved in ``path`` into ``model`` (``model.load_replay_buffer``).

    Whether it is the model's own buffer is the caller's to check (``learner.check_checkpoint``).

    Raises:
        ConfigError (``error``): as ``load_model``: the file is missing or unreadable, empty,
            not a pickle (truncated, overwritten), or a pickle of something else.
    """

    def fault(problem: str) -> ConfigError:
        return error(f"{label} {path} {problem}; {advice}")

    with _opened(path, fault) as handle:
        try:
            model.load_replay_buffer(handle)
        except _UNREADABLE as exc:
            raise fault(f"is not an SB3 replay buffer ({_reason(exc)})") from None


def _check_archive(handle: IO[bytes], fault: Callable[[str], ConfigError]) -> None:
    """The file must be a whole zip archive (every entry's checksum right) holding SB3's ``data``."""
    if not zipfile.is_zipfile(handle):
        raise fault("is not a zip file (truncated or overwritten)")
    _check_entries(handle, fault, ())
    try:
        with zipfile.ZipFile(handle) as archive:
            damaged = archive.testzip()
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, NotImplementedError) as exc:
        raise fault(f"is a damaged zip file ({_reason(exc)})") from None
    finally:
        handle.seek(0)
    if damaged is not None:
        raise fault(f"is damaged (its entry {damaged} fails its checksum)")


def _check_entries(handle: IO[bytes], fault: Callable[[str], ConfigError], entries: tuple[str, ...]) -> None:
    """The archive must hold ``data`` and ``entries`` (a torch learner's ``policy.pth``)."""
    try:
        with zipfile.ZipFile(handle) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError) as exc:
        raise fault(f"is a damaged zip file ({_reason(exc)})") from None
    finally:
        handle.seek(0)
    missing = [name for name in (_DATA_ENTRY, *entries) if name not in names]
    if missing:
        raise fault(f"is truncated or not an SB3 model (it holds no {' or '.join(missing)})")


def _spaces(thing: Any) -> tuple[Any, Any]:
    return thing.observation_space.shape, thing.action_space.shape


@contextlib.contextmanager
def _opened(path: Path, fault: Callable[[str], ConfigError]) -> Iterator[IO[bytes]]:
    """``path`` open for reading, refused (``fault(problem)``) where missing, unreadable or empty."""
    try:
        handle = Path(path).open("rb")  # noqa: SIM115 - closed by the ``with`` below
    except FileNotFoundError:
        raise fault("is missing") from None
    except OSError as exc:
        raise fault(f"cannot be read ({exc.strerror or exc})") from None
    with handle:
        if os.fstat(handle.fileno()).st_size == 0:
            raise fault("is empty (0 bytes)")
        yield handle


def _reason(exc: BaseException) -> str:
    """The first line of an exception's message (its type where it has none), at most 120 characters."""
    lines = str(exc).strip().splitlines()
    text = lines[0] if lines else type(exc).__name__
    return text if len(text) <= 120 else text[:117] + "..."
