"""The one way oar reads a JSON or text file it did not write itself in this run: named errors, never a traceback."""
from __future__ import annotations

import codecs
import json
import os
from pathlib import Path

from oar_data.errors import JSONFormatError, MissingFileError, resource_error


def decode_utf8(path: Path, data: bytes, error: type, what: str) -> str:
    """``data`` as UTF-8 (a leading byte-order mark dropped); else ``error`` (an OARDataError class) naming ``path``
    and the line and byte offset of the first bad byte."""
    bom = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    try:
        return data[bom:].decode("utf-8")  # not json's guess among UTF-8/16/32: the dataset's files are UTF-8
    except UnicodeDecodeError as e:
        at = e.start + bom
        line = data.count(b"\n", 0, at) + 1
        raise error(path, f"line {line} byte {at} ({data[at:at + 1]!r})", f"UTF-8 text: {what}") from None


def read_utf8(path: Path, error: type, what: str) -> str:
    """The text of a UTF-8 file; MissingFileError when it is missing or unreadable, ``error`` when not UTF-8."""
    if not path.is_file():
        raise MissingFileError(path, "file", what)
    try:
        data = path.read_bytes()
    except OSError as e:  # out of open files or memory is not the file's fault: named as such
        raise resource_error(path, e, "reading") or MissingFileError(path, f"file ({e.strerror})", what) from None
    return decode_utf8(path, data, error, what)


def load_json(path: str | os.PathLike, error: type = JSONFormatError):
    """json.load with named errors (``error``, an OARDataError class): a missing file or one that is not a regular
    file (a FIFO would block), bytes that are not UTF-8, malformed JSON, an integer of more than 4300 digits or
    nesting deeper than Python's stack name the file and the position."""
    path = Path(path)
    text = read_utf8(path, error, "an existing JSON file (UTF-8)")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(path, f"line {e.lineno} column {e.colno}: {e.msg}", "valid JSON") from None
    except (ValueError, RecursionError) as e:  # an integer of > 4300 digits, nesting deeper than Python's stack
        raise error(path, f"content ({type(e).__name__}: {str(e)[:80]})", "valid JSON") from None

