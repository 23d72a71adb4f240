"""Shared fixtures: one PyBullet backend per test module (creating a client costs ~50 ms)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from bertctl.core.config import GaitConfig, load_gait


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
