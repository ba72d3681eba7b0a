"""Reading a user's input file safely: size, encoding, nesting and numbers, before any use.

Every loader (scenario and sweep TOML, reference case JSON, reference trace and sweep table CSV)
reads through these functions, so a hostile or careless file is one clear reason, never a
traceback: a file too large to be an input, bytes that are not UTF-8 (a Latin-1 ``é``, a UTF-16
file, ``ff fe`` appended to a table), a UTF-8 byte order mark (accepted: it is only removed), a
structure nested hundreds deep (Python's parsers would raise RecursionError), or an integer no
float can hold (``stop_time = 10**339`` would raise OverflowError where the value is used).

Each function raises :class:`InputContentError` with the reason (and, for a value, the dotted
key where it is); the loader turns it into its own error naming the file.
"""
from __future__ import annotations

import math
from pathlib import Path

from plant.errors import WAcrobotError

__all__ = ["InputContentError", "read_text", "decode_text", "load_toml", "load_json",
           "parse_toml", "parse_json", "check_tree", "missing_file_reason", "missing_folder_reason",
           "MAX_INPUT_BYTES", "MAX_DEPTH", "MAX_INTEGER"]

#: A scenario, sweep or case file is a few kB; 16 MB is far beyond any real one.
MAX_INPUT_BYTES = 16 * 1024 * 1024
#: Tables and arrays nested deeper than this are refused (the real files nest 3 deep).
MAX_DEPTH = 32
#: TOML's integers are 64-bit; larger ones (which tomllib and json accept) are refused.
MAX_INTEGER = 2 ** 63 - 1

_BOMS = ((b"\xef\xbb\xbf", None), (b"\xff\xfe\x00\x00", "UTF-32"), (b"\x00\x00\xfe\xff", "UTF-32"),
         (b"\xff\xfe", "UTF-16"), (b"\xfe\xff", "UTF-16"))


def missing_file_reason(path) -> str | None:
    """Why ``path`` cannot be read as an input file, in a few words, or None if it is a file.

    One wording for every loader: a path that exists but is a folder or a device is not
    reported as missing (the user would look for a typo that is not there).
    """
    path = Path(path)
    if path.is_file():
        return None
    if path.is_dir():
        return "is a folder, not a file"
    if path.exists():
        return "is not a regular file"
    return "no such file"


def missing_folder_reason(path) -> str | None:
    """Why ``path`` cannot be used as an input folder, in a few words, or None if it is one."""
    path = Path(path)
    if path.is_dir():
        return None
    return "is a file, not a folder" if path.exists() else "no such folder"


class InputContentError(WAcrobotError, ValueError):
    """What is wrong with an input file's content (one line), and where (``key``, dotted)."""

    def __init__(self, reason, key=None):
        self.reason, self.key = reason, key
        super().__init__(f"key '{key}': {reason}" if key else reason)


def decode_text(data: bytes, what="text") -> str:
    """``data`` as UTF-8 text (a leading byte order mark removed), else InputContentError."""
    for bom, encoding in _BOMS:
        if data.startswith(bom):
            if encoding is None:
                data = data[len(bom):]
                break
            raise InputContentError(f"not a UTF-8 text file: it is {encoding} (byte order mark "
                                    f"{bom.hex(' ')}); save the {what} file as UTF-8")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        byte = data[exc.start]
        hint = (f" (0x{byte:02x} is '{bytes([byte]).decode('latin-1')}' in Latin-1: save the "
                "file as UTF-8)" if 0xa0 <= byte <= 0xff else "")
        raise InputContentError(f"not a UTF-8 text file (byte {exc.start}: {exc.reason})"
                                f"{hint}; {what} files are UTF-8") from None
    if "\x00" in text:
        raise InputContentError(f"not a {what} file (byte {text.index(chr(0))} is a NUL byte)")
    return text


def read_text(path, what="text", max_bytes=MAX_INPUT_BYTES) -> str:
    """Read ``path`` as UTF-8 text after checking its size (see :func:`decode_text`).

    Raises
    ------
    InputContentError
        Too large, not UTF-8 (or UTF-16/32), NUL bytes.
    OSError
        The file cannot be read (the loader names it).
    """
    path = Path(path)
    size = path.stat().st_size
    if size > max_bytes:
        raise InputContentError(f"{size:,} bytes is too large for a {what} file (at most "
                                f"{max_bytes:,})")
    with open(path, "rb") as handle:
        data = handle.read(max_bytes + 1)
    if len(data) > max_bytes:      # grew while read (a pipe, a growing file)
        raise InputContentError(f"more than {max_bytes:,} bytes is too large for a {what} file")
    return decode_text(data, what)


def load_toml(path, what) -> dict:
    """:func:`read_text` then :func:`parse_toml` (InputContentError, or OSError)."""
    return parse_toml(read_text(path, what))


def load_json(path, what):
    """:func:`read_text` then :func:`parse_json` (InputContentError, or OSError)."""
    return parse_json(read_text(path, what))


def parse_toml(text: str) -> dict:
    """``tomllib.loads`` then :func:`check_tree`; a syntax error is InputContentError."""
    import tomllib

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputContentError(f"not valid TOML: {exc}") from None
    except RecursionError:
        raise InputContentError(f"nested too deeply (more than {MAX_DEPTH} levels of tables or "
                                "arrays)") from None
    check_tree(data)
    return data


def parse_json(text: str):
    """``json.loads`` (``NaN``, ``Infinity`` and ``1e400``, which is no float, refused) then
    :func:`check_tree`."""
    import json

    def no_constant(name):
        raise InputContentError(f"{name} is not a number JSON allows (give a finite number)")

    def finite(literal):
        number = float(literal)
        if not math.isfinite(number):
            raise InputContentError(f"{literal[:40]} is beyond the range of a float (1.8e308)")
        return number

    try:
        data = json.loads(text, parse_constant=no_constant, parse_float=finite)
    except json.JSONDecodeError as exc:
        raise InputContentError(f"not valid JSON: {exc}") from None
    except RecursionError:
        raise InputContentError(f"nested too deeply (more than {MAX_DEPTH} levels of objects or "
                                "arrays)") from None
    except ValueError as exc:          # an integer of more than 4300 digits
        raise InputContentError(f"not valid JSON: {exc}") from None
    check_tree(data)
    return data


def check_tree(data, max_depth=MAX_DEPTH):
    """Refuse nesting deeper than ``max_depth`` and integers beyond 64 bits (iterative, so any
    depth is safe; the key of a refused value is named, dotted)."""
    stack = [(data, "", 0)]
    while stack:
        value, key, depth = stack.pop()
        if isinstance(value, (dict, list)):
            if depth >= max_depth:
                raise InputContentError(f"nested more than {max_depth} levels deep", key or None)
            items = value.items() if isinstance(value, dict) else enumerate(value)
            for name, item in items:
                child = (f"{key}.{name}" if key else str(name)) if isinstance(value, dict) \
                    else f"{key}[{name}]"
                stack.append((item, child, depth + 1))
        elif isinstance(value, bool):
            continue
        elif isinstance(value, int) and abs(value) > MAX_INTEGER:
            digits = len(str(abs(value))) if abs(value) < 10 ** 4000 else "thousands of"
            raise InputContentError(f"the integer of {digits} digits is beyond the 64-bit range "
                                    f"(|n| <= {MAX_INTEGER}); give a number that fits", key)
