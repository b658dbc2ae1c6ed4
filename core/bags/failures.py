"""What can go wrong reading a bag, and the one-line :class:`BagError` it becomes.

rosbags 0.11 raises its own ``AnyReaderError`` on open, but damaged data can also surface
later, mid-iteration, as ``rosbag1.ReaderError``, ``rosbag2.ReaderError``, ``KeyError``
(unknown type), ``RuntimeError`` (lz4), ``OSError`` (bz2), zstd and apsw (sqlite) errors,
``UnicodeDecodeError``, ``AssertionError``, ``struct.error``, ``IndexError``, ``ValueError``,
``MemoryError`` or ``OverflowError`` (a corrupt record length in an MCAP file),
``TypeError`` (a damaged ``metadata.yaml``), ``EOFError`` (truncated zstd storage) or
``SyntaxError`` (a damaged message definition, which rosbags compiles).
:data:`READ_ERRORS` is that list; callers wrap exactly the rosbags call that can fail.
"""

from __future__ import annotations

import importlib
import struct
from pathlib import Path

from rosbags.highlevel import AnyReaderError
from rosbags.rosbag1 import ReaderError as Rosbag1ReaderError
from rosbags.rosbag2 import ReaderError as Rosbag2ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from ..errors import BagError, Problem


def _optional_error(module: str, name: str) -> tuple[type[Exception], ...]:
    """The exception class ``module.name`` of one of rosbags' own dependencies, if installed."""
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return ()
    return (cls,) if isinstance(cls, type) and issubclass(cls, Exception) else ()


#: Exceptions rosbags lets through when a bag is damaged (on open or mid-iteration).
READ_ERRORS: tuple[type[Exception], ...] = (
    AnyReaderError,
    Rosbag1ReaderError,
    Rosbag2ReaderError,
    SerdeError,
    TypesysError,
    KeyError,
    IndexError,
    RuntimeError,
    OSError,
    UnicodeDecodeError,
    AssertionError,
    struct.error,
    ValueError,
    MemoryError,  # a corrupt record length makes rosbags try to read gigabytes (mcap)
    TypeError,  # a damaged metadata.yaml: a field of the wrong type (str + int on open)
    OverflowError,  # a corrupt length too large for a C size (mcap skip)
    EOFError,  # a truncated zstd-compressed storage file
    SyntaxError,  # a damaged message definition: rosbags compiles the generated type
    *_optional_error("apsw", "Error"),  # sqlite3 storage
    *_optional_error("backports.zstd", "ZstdError"),  # zstd on Python < 3.14
    *_optional_error("compression.zstd", "ZstdError"),  # zstd on Python >= 3.14
)


def describe(exc: BaseException) -> str:
    """An exception as one line: its message, or its type when the message is empty."""
    text = " ".join(str(exc).split())
    if isinstance(exc, AnyReaderError | Rosbag1ReaderError | Rosbag2ReaderError) and text:
        return text
    name = type(exc).__name__
    return f"{name}: {text}" if text else name


def bag_error(file: str | Path | None, what: str) -> BagError:
    """A :class:`BagError` whose message and single problem line are ``"<file>: <what>"``."""
    where = str(file) if file is not None else None
    message = f"{where}: {what}" if where else what
    return BagError(message, file=where, problems=[Problem(what, where)])
