"""Shared fixtures: one PyBullet backend per test module (creating a client costs ~50 ms)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from bertctl.config import GaitConfig, load_gait


@pytest.fixture(scope="module")
def sim() -> Iterator[object]:
    """A PyBullet backend with bert's default springs."""
    from bertctl.backends.pybullet_sim import PyBulletSim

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
