"""The treadmill's surface: PyBullet's flat plane, or a heightfield with small bumps redrawn for
every trial (``NoiseSettings.floor_roughness_m``), as a belt over its slats is never quite flat."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Floor"]

_PARKED_Z_M = -1.0  # where the unused surface waits, well below the other one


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
        length_m: float = 3.2,
        width_m: float = 1.2,
        cell_m: float = 0.02,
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
        heights = np.random.default_rng(seed).normal(0.0, roughness_m, self._rows * self._cols)
        heights -= heights.mean()
        self._lay(heights.tolist())
        # Bullet centres a heightfield on the middle of its height range: shift it back so that
        # the heights are heights above z = 0.
        c.resetBasePositionAndOrientation(self._field, [0, 0, (heights.max() + heights.min()) / 2], [0, 0, 0, 1])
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
