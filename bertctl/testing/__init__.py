"""Stand-ins for tests and users: a fake backend with no simulator, and the robot driver stub.

``FakeBackend`` lives with the other backends (``bertctl.robot.fake_backend``, so that
``make_backend("fake")`` can build it); it is imported here at once, as it needs numpy only.
The driver stub (PyBullet behind protocol v1) is imported when first used.
"""

from bertctl._lazy import lazy_exports
from bertctl.robot.fake_backend import FakeBackend as FakeBackend
from bertctl.robot.fake_backend import FakeSettings as FakeSettings

_EXPORTS = {
    "DriverStub": "driver_stub",
    "StubSettings": "stub_rules",
    "parse_injection": "driver_stub",
    "stub_limits": "driver_stub",
}
__all__ = sorted([*_EXPORTS, "FakeBackend", "FakeSettings"])
__getattr__, _ = lazy_exports(__name__, _EXPORTS)


def __dir__() -> list[str]:
    return __all__
