"""bertctl: learning legged locomotion on DLR's elastic quadruped bert.

Heavy dependencies (pybullet, torch) are imported lazily by the modules that need them.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("bertctl")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
