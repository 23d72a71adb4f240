"""bertctl's side of a robot driver: the wire protocol, the safety limits, the hardware backend.

Imports ``bertctl.core`` only; no simulator.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "AutoOperator": "operators",
    "CLIENT_FRAMES": "frames",
    "Connection": "protocol",
    "DEFAULT_PORT": "protocol",
    "DRIVER_FRAMES": "frames",
    "DriverLostError": "protocol",
    "DriverTimeoutError": "protocol",
    "FAULTS": "protocol",
    "FrameError": "frames",
    "HardwareBackend": "client",
    "HardwareFault": "client",
    "ImplausibleFrameError": "plausibility",
    "MAX_DURATION_S": "frames",
    "BERT_JOINT_NAMES": "plausibility",
    "Operator": "operators",
    "OperatorAbort": "operators",
    "PROTOCOL_VERSION": "protocol",
    "PromptOperator": "operators",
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
