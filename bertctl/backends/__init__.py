"""Backends: what runs the robot (the PyBullet model, later the hardware driver)."""

from bertctl.backends.base import Backend

__all__ = ["Backend"]
