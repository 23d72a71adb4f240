"""Shared fixtures (one PyBullet backend per test module: creating a client costs ~50 ms) and
the test tiers.

Tiers (docs/architecture.md, "Tests in tiers"): a test that needs PyBullet is marked ``sim``,
one that takes over 20 s ``slow``; ``pytest -m "not sim"`` runs the rest, without a simulator.
``sim`` is set here for every test that uses the ``sim`` fixture, lives in a
module that imports ``pybullet`` or ``bertctl.robot.pybullet_sim``, or imports them (or names
``PyBulletSim``) in its own body; tests that need PyBullet in another way (a ``bertctl``
subprocess on the default backend, a report that records a trajectory) are marked by hand.
"""

from __future__ import annotations

import ast
import functools
import inspect
import textwrap
from collections.abc import Iterator
from types import ModuleType

import pytest

from bertctl.core.config import GaitConfig, load_gait

_PYBULLET_MODULES = (
    "pybullet",
    "pybullet_utils",
    "pybullet_data",
    "bertctl.robot.pybullet_sim",
    "mujoco",
    "bertctl.robot.mujoco_sim",
)


def _names_pybullet(tree: ast.AST) -> bool:
    """Whether the code imports PyBullet or the PyBullet backend, or names ``PyBulletSim``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module, *(f"{node.module}.{alias.name}" for alias in node.names)]
        elif isinstance(node, ast.Name | ast.Attribute):
            names, name = [], node.id if isinstance(node, ast.Name) else node.attr
            if name == "PyBulletSim":
                return True
        else:
            continue
        if any(n == m or n.startswith(f"{m}.") for n in names for m in _PYBULLET_MODULES):
            return True
    return False


@functools.cache
def _module_needs_pybullet(module: ModuleType) -> bool:
    """Whether a test module imports PyBullet at its top level."""
    try:
        tree = ast.parse(inspect.getsource(module))
    except (OSError, TypeError, SyntaxError):
        return False
    top_level = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    return any(_names_pybullet(node) for node in top_level)


def _function_needs_pybullet(function: object) -> bool:
    try:
        return _names_pybullet(ast.parse(textwrap.dedent(inspect.getsource(function))))  # type: ignore[arg-type]
    except (OSError, TypeError, SyntaxError):
        return False


def needs_pybullet(item: pytest.Item) -> bool:
    """Whether a collected test needs PyBullet by the rules of this module's docstring."""
    if "sim" in getattr(item, "fixturenames", ()):
        return True
    module = getattr(item, "module", None)
    if module is not None and _module_needs_pybullet(module):
        return True
    function = getattr(item, "function", None)
    return function is not None and _function_needs_pybullet(function)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``sim`` every test that needs PyBullet (see the module's docstring)."""
    for item in items:
        if item.get_closest_marker("sim") is None and needs_pybullet(item):
            item.add_marker(pytest.mark.sim)


@pytest.fixture(scope="module")
def sim() -> Iterator[object]:
    """A PyBullet backend with bert's default springs."""
    from bertctl.robot.pybullet_sim import PyBulletSim

    backend = PyBulletSim()
    yield backend
    backend.close()


@pytest.fixture(scope="session")
def trot() -> GaitConfig:
    """The trot study file."""
    return load_gait("trot")


@pytest.fixture(scope="session")
def pronk() -> GaitConfig:
    """The pronk study file."""
    return load_gait("pronk")


# The driver stub's watchdog for tests that are not about the watchdog: long enough that a
# loaded laptop (both cores busy, the client descheduled for a second) never trips it mid-trial.
# Tests about the watchdog give it the protocol's 100 ms, or a clock they move themselves.
LOADED_WATCHDOG_S = 5.0


class StubProcess:
    """A ``bertctl driver-stub`` on a free loopback port, in its own process (ARGS: its options).

    ``watchdog_s``: its watchdog window (None: the stub's own default or ARGS' ``--watchdog-ms``).
    """

    def __init__(self, *args: str, watchdog_s: float | None = LOADED_WATCHDOG_S) -> None:
        import re
        import subprocess

        window = () if watchdog_s is None else ("--watchdog-ms", str(round(watchdog_s * 1000)))
        self.process = subprocess.Popen(
            bertctl_command("driver-stub", "--port", "0", *window, *args),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = self.process.stderr.readline()
        match = re.search(r"listening on ([\d.]+):(\d+)", line)
        assert match, line
        self.address = f"{match[1]}:{match[2]}"

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
        self.process.wait(timeout=10)


def run_cli(capfd: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """Run ``bertctl ARGS`` in-process; return (exit code, stdout, stderr) at the fd level."""
    from bertctl.cli import main

    code = 0
    try:
        main(list(args))
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capfd.readouterr()
    return code, out, err


def bertctl_command(*args: str) -> list[str]:
    """argv of ``python -m bertctl ARGS`` with this interpreter."""
    import sys

    return [sys.executable, "-m", "bertctl", *args]


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """A private PostgreSQL 15 server on loopback, started for the test session.

    ``BERTCTL_TEST_POSTGRES_URL`` points at an existing server instead. Without PostgreSQL's
    binaries the tests that need it are skipped, except under CI, where that is an error.
    """
    import os
    import shutil
    import socket
    import subprocess

    if url := os.environ.get("BERTCTL_TEST_POSTGRES_URL"):
        yield url
        return
    bindir = "/usr/lib/postgresql/15/bin"
    if not os.path.exists(f"{bindir}/initdb"):
        if os.environ.get("CI"):
            pytest.fail("PostgreSQL 15 is not installed, but CI must test against it")
        pytest.skip("PostgreSQL 15 is not installed")
    import pwd
    import tempfile
    from pathlib import Path

    # initdb refuses to run as root: as root, the server runs as the postgres user, in a
    # folder that user can reach (pytest's own temp folders are private to root).
    as_root = os.geteuid() == 0
    data = Path(tempfile.mkdtemp(prefix="bertctl-pg-")) / "data"
    data.parent.chmod(0o755)
    if as_root:
        os.chown(data.parent, pwd.getpwnam("postgres").pw_uid, -1)
    as_postgres = ["runuser", "-u", "postgres", "--"] if as_root else []
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    subprocess.run(
        [*as_postgres, f"{bindir}/initdb", "-D", str(data), "--auth=trust", "-U", "postgres"],
        check=True,
        capture_output=True,
    )
    options = f"-p {port} -c listen_addresses=127.0.0.1 -k {data} -c max_connections=100 -c fsync=off"
    subprocess.run(
        [
            *as_postgres,
            f"{bindir}/pg_ctl",
            "-D",
            str(data),
            "-o",
            options,
            "-w",
            "-l",
            str(data / "server.log"),
            "start",
        ],
        check=True,
        capture_output=True,
    )
    try:
        subprocess.run(
            [f"{bindir}/createdb", "-h", "127.0.0.1", "-p", str(port), "-U", "postgres", "bertctl"],
            check=True,
            capture_output=True,
        )
        yield f"postgresql+psycopg2://postgres@127.0.0.1:{port}/bertctl"
    finally:
        subprocess.run(
            [*as_postgres, f"{bindir}/pg_ctl", "-D", str(data), "-m", "immediate", "stop"], capture_output=True
        )
        shutil.rmtree(data.parent, ignore_errors=True)
