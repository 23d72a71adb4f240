"""The treadmill's surface: PyBullet's flat plane, or a heightfield with small bumps redrawn for
every trial (``NoiseSettings.floor_roughness_m``), as a belt over its slats is never quite flat."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["FLOOR_CELL_M", "FLOOR_LENGTH_M", "FLOOR_WIDTH_M", "Floor", "bump_heights_m"]

_PARKED_Z_M = -1.0  # where the unused surface waits, well below the other one
# The bumpy floor's grid: the treadmill and a margin, centred on the origin, a height every 2 cm.
FLOOR_LENGTH_M, FLOOR_WIDTH_M, FLOOR_CELL_M = 3.2, 1.2, 0.02


def bump_heights_m(roughness_m: float, seed: int, count: int) -> list[float]:
    """``count`` heights of a bumpy floor (m, mean 0): Gaussian of standard deviation
    ``roughness_m`` drawn from ``seed`` (both engines' floors lay the same draw)."""
    heights = np.random.default_rng(seed).normal(0.0, roughness_m, count)
    heights -= heights.mean()
    return heights.tolist()


class Floor:
    """Owns the plane and a heightfield over the tracked area, parked below the plane while the
    floor is flat. Both exist from the start: ``restoreState`` needs the bodies it saved.

    Args:
        client: the simulation's BulletClient.
        pb: the pybullet module (its constants).
        plane: the flat plane's body.
        friction: the belt's lateral friction (both surfaces).
        length_m, width_m: the heightfield's extent, centred on the origin (the treadmill and a margin).
        cell_m: distance between two heights.
    """

    def __init__(
        self,
        client: Any,
        pb: Any,
        plane: int,
        friction: float,
        length_m: float = FLOOR_LENGTH_M,
        width_m: float = FLOOR_WIDTH_M,
        cell_m: float = FLOOR_CELL_M,
    ) -> None:
        self._client, self._pb, self.plane, self._friction = client, pb, plane, friction
        self._rows, self._cols = round(length_m / cell_m) + 1, round(width_m / cell_m) + 1
        self._cell_m = cell_m
        self._shape: int | None = None
        self._field: int | None = None
        self._lay([0.0] * (self._rows * self._cols))
        client.resetBasePositionAndOrientation(self._field, [0, 0, _PARKED_Z_M], [0, 0, 0, 1])
        self.body = plane

    def place(self, roughness_m: float, seed: int) -> int:
        """Lay the surface for a trial: flat when ``roughness_m`` is 0, else Gaussian bumps of that
        standard deviation drawn from ``seed``. Call after every ``restoreState`` (it restores the
        bodies' saved poses). Returns the body the robot stands on."""
        c = self._client
        if roughness_m <= 0:
            c.resetBasePositionAndOrientation(self._field, [0, 0, _PARKED_Z_M], [0, 0, 0, 1])
            c.resetBasePositionAndOrientation(self.plane, [0, 0, 0], [0, 0, 0, 1])
            self.body = self.plane
            return self.body
        heights = bump_heights_m(roughness_m, seed, self._rows * self._cols)
        self._lay(heights)
        # Bullet centres a heightfield on the middle of its height range: shift it back so that
        # the heights are heights above z = 0.
        c.resetBasePositionAndOrientation(self._field, [0, 0, (max(heights) + min(heights)) / 2], [0, 0, 0, 1])
        c.resetBasePositionAndOrientation(self.plane, [0, 0, _PARKED_Z_M], [0, 0, 0, 1])
        self.body = self._field  # type: ignore[assignment]
        return self.body

    def _lay(self, heights: list[float]) -> None:
        c, pb = self._client, self._pb
        args = {
            "shapeType": pb.GEOM_HEIGHTFIELD,
            "meshScale": [self._cell_m, self._cell_m, 1.0],
            "heightfieldData": heights,
            "numHeightfieldRows": self._rows,
            "numHeightfieldColumns": self._cols,
        }
        if self._shape is None:
            self._shape = c.createCollisionShape(**args)
            self._field = c.createMultiBody(baseMass=0, baseCollisionShapeIndex=self._shape)
            c.changeDynamics(self._field, -1, lateralFriction=self._friction)
        else:
            c.createCollisionShape(**args, replaceHeightfieldIndex=self._shape)
