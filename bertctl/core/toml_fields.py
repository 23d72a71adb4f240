"""Reading bertctl's TOML files within limits, and typed reads of a parsed table's fields, each
raising ``ConfigError`` that says where.

Every TOML file bertctl reads (study, model, parameter set, calibration target and paper files)
goes through ``read_toml``: a file larger than ``TOML_BYTES_MAX``, nested deeper than
``TOML_DEPTH_MAX`` or holding an integer longer than ``TOML_INT_DIGITS_MAX`` digits is refused
in one line before, or instead of, what it would cost to parse and use (a 3 GB file read whole, a
50,000-deep array's ``RecursionError``, a 50,000-part dotted key's minutes in ``tomllib``).

``where`` is the place a reader finds the field at (``[calibration] seeds``,
``[[target]] #2 weight``); the caller adds the file's name.
"""

from __future__ import annotations

import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError

__all__ = [
    "TOML_BYTES_MAX",
    "TOML_DEPTH_MAX",
    "TOML_INT_DIGITS_MAX",
    "check_known_keys",
    "number_field",
    "positive_field",
    "read_toml",
    "read_toml_text",
    "string_field",
    "table_field",
]

# The largest file bertctl ships (studies/paper/results.toml) holds 9.7 kB; the deepest nests 3
# levels; no integer in them passes 3 digits: a hundred times each, and more.
TOML_BYTES_MAX = 1 << 20
TOML_DEPTH_MAX = 32
TOML_INT_DIGITS_MAX = 30
# A key of more than TOML_DEPTH_MAX dotted parts: tomllib's time grows with the square of the
# parts (50,000 take 40 s), so such a key is refused before parsing. Each part is a bare key or a
# quoted one; a part starts a run only where no key character comes before it.
_DOTTED_KEY = re.compile(
    r"""(?<![A-Za-z0-9_"'-])(?:(?:[A-Za-z0-9_-]++|"(?:[^"\\\n]|\\.)*+"|'[^'\n]*+')[ \t]*+\.[ \t]*+)"""
    rf"{{{TOML_DEPTH_MAX},}}"
)


def read_toml(path: Path, failure: str) -> dict[str, Any]:
    """The parsed TOML file ``path``, within the limits above.

    Raises:
        ConfigError: ``failure`` followed by why: the file cannot be read, is not a regular file,
            is too large, is not UTF-8 TOML, is nested too deep or holds too long an integer.
    """
    return read_toml_text(path, failure)[1]


def read_toml_text(path: Path, failure: str) -> tuple[str, dict[str, Any]]:
    """``read_toml``, with the file's text as well (for a file stored as it was read)."""
    try:
        text = _bounded_text(Path(path))
        if _DOTTED_KEY.search(text):
            raise ConfigError(f"a dotted key of more than {TOML_DEPTH_MAX} parts")
        data = tomllib.loads(text)
        _check_shape(data)
    except ConfigError as exc:
        raise ConfigError(f"{failure}: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{failure}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{failure}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{failure}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{failure}: nested deeper than {TOML_DEPTH_MAX} levels") from None
    except ValueError:  # int(): more digits than Python converts (sys.get_int_max_str_digits)
        raise ConfigError(f"{failure}: an integer longer than {TOML_INT_DIGITS_MAX} digits") from None
    return text, data


def _bounded_text(path: Path) -> str:
    """The file's text, read only if it is a regular file of at most ``TOML_BYTES_MAX`` bytes:
    a sparse 3 GB file is refused from its size, unread, and a file that grows meanwhile is read
    no further than one byte past the limit. Opened without blocking: a FIFO is refused, not
    waited on for a writer."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError("not a regular file")
        _check_size(info.st_size)
        raw = _read_at_most(fd, TOML_BYTES_MAX + 1)
    finally:
        os.close(fd)
    _check_size(len(raw))
    return raw.decode("utf-8")


def _check_size(size_bytes: int) -> None:
    if size_bytes > TOML_BYTES_MAX:
        raise ConfigError(f"{size_bytes:,} bytes, larger than bertctl reads ({TOML_BYTES_MAX >> 20} MiB)")


def _read_at_most(fd: int, limit_bytes: int) -> bytes:
    chunks: list[bytes] = []
    while limit_bytes > 0 and (chunk := os.read(fd, min(limit_bytes, 1 << 16))):
        chunks.append(chunk)
        limit_bytes -= len(chunk)
    return b"".join(chunks)


def _check_shape(data: dict[str, Any]) -> None:
    """Refuse tables and arrays nested deeper than ``TOML_DEPTH_MAX`` and integers longer than
    ``TOML_INT_DIGITS_MAX`` digits (a hexadecimal one has no conversion limit). Iterative: the
    walk itself cannot recurse too deep."""
    largest = 10**TOML_INT_DIGITS_MAX
    pending: list[tuple[Any, int]] = [(data, 1)]
    while pending:
        value, depth = pending.pop()
        if isinstance(value, (dict, list)):
            if depth > TOML_DEPTH_MAX:
                raise ConfigError(f"nested deeper than {TOML_DEPTH_MAX} levels")
            items = value.values() if isinstance(value, dict) else value
            pending.extend((item, depth + 1) for item in items)
        elif isinstance(value, int) and not isinstance(value, bool) and abs(value) >= largest:
            raise ConfigError(f"an integer longer than {TOML_INT_DIGITS_MAX} digits")


def check_known_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    """Raise on the first key of ``table`` (sorted) that is not in ``allowed``."""
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; known: {', '.join(sorted(allowed))}")


def table_field(value: Any, where: str) -> dict[str, Any]:
    """``value`` if it is a table."""
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table")
    return value


def string_field(value: Any, where: str) -> str:
    """``value`` if it is a string."""
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a string, got {value!r}")
    return value


def number_field(value: Any, where: str) -> float:
    """``value`` as a float, if it is a finite int or float (not a bool)."""
    if not is_finite_number(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def positive_field(value: Any, where: str) -> float:
    """``value`` as a float, if it is a finite number above 0."""
    number = number_field(value, where)
    if number <= 0:
        raise ConfigError(f"{where} must be above 0, got {number:g}")
    return number
