"""bertctl's side of a robot driver: the wire protocol, the safety limits, the hardware backend.

Imports ``bertctl.core`` only; no simulator.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "AutoOperator": "client",
    "CONTROL_TYPES": "protocol",
    "Connection": "protocol",
    "DEFAULT_PORT": "protocol",
    "DriverLostError": "protocol",
    "FAULTS": "protocol",
    "HardwareBackend": "client",
    "HardwareFault": "client",
    "Operator": "client",
    "OperatorAbort": "client",
    "PROTOCOL_VERSION": "protocol",
    "PromptOperator": "client",
    "ProtocolError": "protocol",
    "SafetyLimits": "safety",
    "UnsafeCommandError": "safety",
    "clamp_targets": "safety",
    "is_loopback": "protocol",
    "parse_address": "protocol",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
