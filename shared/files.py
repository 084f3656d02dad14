"""Reading the user's text files (configurations, paths, recordings, traces) so that every
problem is one of the project's errors naming the file, never a traceback.

    read_text(path, "CSV path", ConfigError) -> str
    check_position_m(x_m, "x_m", "CSV path 'p.csv' line 3", ConfigError)

A directory, a missing or unreadable file and bytes that are not UTF-8 each raise ``error``
with a one-line message: ``CSV path '/tmp/p.csv' line 3: not UTF-8 text (byte 0xff)``.
"""

from __future__ import annotations

import math
from pathlib import Path

from shared.errors import TeleopError


def describe_os_error(err: OSError) -> str:
    """``Is a directory`` / ``No such file or directory`` (no errno, no repeated path)."""
    return err.strerror or type(err).__name__


def decode_utf8(data: bytes, what: str, path: Path | str, error: type[TeleopError]) -> str:
    """``data`` as UTF-8 text (a leading BOM dropped); else ``error`` naming file and line."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise error(
            f"{what} {str(path)!r} line {line}: not UTF-8 text (byte 0x{data[err.start]:02x})"
        ) from None


def read_text(path: Path, what: str, error: type[TeleopError]) -> str:
    """The whole of ``path`` as UTF-8 text; any problem is ``error`` naming ``what`` and file."""
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise error(f"{what} {str(path)!r} cannot be read: {describe_os_error(err)}") from None
    return decode_utf8(data, what, path, error)


MAX_ABS_POSITION_M = 10.0
"""No workspace of this project reaches this far from the world origin: a position beyond it
in a file (1e300, a unit mix-up) is rejected when the file is read, not followed."""


def check_position_m(value: float, column: str, where: str, error: type[TeleopError]) -> None:
    """``error`` naming ``where`` (file and line) and ``column`` unless ``value`` is a finite
    position within ±:data:`MAX_ABS_POSITION_M`."""
    if not (math.isfinite(value) and abs(value) <= MAX_ABS_POSITION_M):
        raise error(
            f"{where} column {column}: {value!r} m is not a plausible position "
            f"(finite, within ±{MAX_ABS_POSITION_M:g} m)"
        )
