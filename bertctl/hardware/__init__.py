"""bertctl's side of a robot driver: the wire protocol, the safety limits, the hardware backend.

Imports ``bertctl.core`` only; no simulator.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "AutoOperator": "client",
    "CLIENT_FRAMES": "frames",
    "Connection": "protocol",
    "DEFAULT_PORT": "protocol",
    "DRIVER_FRAMES": "frames",
    "DriverLostError": "protocol",
    "FAULTS": "protocol",
    "FrameError": "frames",
    "HardwareBackend": "client",
    "HardwareFault": "client",
    "MAX_DURATION_S": "frames",
    "Operator": "client",
    "OperatorAbort": "client",
    "PROTOCOL_VERSION": "protocol",
    "PromptOperator": "client",
    "ProtocolError": "protocol",
    "SafetyLimits": "safety",
    "UnsafeCommandError": "safety",
    "check_frame": "frames",
    "clamp_targets": "safety",
    "commanded_velocity": "safety",
    "is_loopback": "protocol",
    "parse_address": "protocol",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
