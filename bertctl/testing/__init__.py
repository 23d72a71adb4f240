"""Stand-ins for tests and users: a fake backend with no simulator, and the robot driver stub."""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "DriverStub": "driver_stub",
    "StubSettings": "driver_stub",
    "parse_injection": "driver_stub",
    "stub_limits": "driver_stub",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
