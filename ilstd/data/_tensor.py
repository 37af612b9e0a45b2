"""Reader for Mitsuba's ``tensor_file`` container (NumPy only).

The layout (Mitsuba's ``tensor_file`` format), all little-endian:

* magic ``b"tensor_file\\0"`` (12 bytes), then ``uint8`` major and minor version (1, 0);
* ``uint32`` field count; per field: ``uint16`` name length + UTF-8 name, ``uint16`` ndim,
  ``uint8`` dtype code, ``uint64`` absolute payload offset, ``ndim`` ``uint64`` extents;
* each payload is a C-ordered array at its offset.

Every inconsistency raises :class:`ValueError` with the file name and the reason.
"""
from __future__ import annotations

import os
import struct

import numpy as np

__all__ = ["MAGIC", "DTYPES", "read_tensor_file"]

MAGIC = b"tensor_file\0"
VERSION = (1, 0)

#: dtype codes of the format (Mitsuba's ``Struct::Type``)
DTYPES: dict[int, np.dtype] = {
    1: np.dtype("u1"), 2: np.dtype("i1"), 3: np.dtype("<u2"), 4: np.dtype("<i2"),
    5: np.dtype("<u4"), 6: np.dtype("<i4"), 7: np.dtype("<u8"), 8: np.dtype("<i8"),
    9: np.dtype("<f2"), 10: np.dtype("<f4"), 11: np.dtype("<f8"),
}


def read_tensor_file(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read all fields of a ``tensor_file`` into a dict of (read-only, native-order) arrays.

    Raises ``ValueError`` for a wrong magic, an unsupported version, a header that ends early,
    an unknown dtype code, a duplicate field name, or a payload that extends past the end of the
    file. ``FileNotFoundError`` and other ``OSError`` pass through unchanged.
    """
    name = os.fspath(path)
    with open(name, "rb") as fh:
        buf = fh.read()

    def fail(msg: str) -> ValueError:
        return ValueError(f"{name}: not a valid tensor_file: {msg}")

    pos = 0

    def take(fmt: str, what: str) -> tuple:
        nonlocal pos
        size = struct.calcsize(fmt)
        if pos + size > len(buf):
            raise fail(f"truncated header (reading {what} at byte {pos}, file has {len(buf)} bytes)")
        out = struct.unpack_from(fmt, buf, pos)
        pos += size
        return out

    if len(buf) < len(MAGIC) or buf[: len(MAGIC)] != MAGIC:
        raise fail(f"bad magic {buf[:len(MAGIC)]!r}, expected {MAGIC!r}")
    pos = len(MAGIC)
    version = take("<BB", "version")
    if version != VERSION:
        raise fail(f"unsupported version {version[0]}.{version[1]} (only 1.0 is supported)")
    (n_fields,) = take("<I", "field count")

    header: dict[str, tuple[np.dtype, tuple[int, ...], int]] = {}
    for k in range(n_fields):
        (name_len,) = take("<H", f"name length of field {k}")
        if pos + name_len > len(buf):
            raise fail(f"truncated header (name of field {k})")
        try:
            fname = buf[pos : pos + name_len].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise fail(f"field {k} has a name that is not UTF-8") from exc
        pos += name_len
        ndim, code, offset = take("<HBQ", f"descriptor of field {fname!r}")
        shape = take(f"<{ndim}Q", f"shape of field {fname!r}") if ndim else ()
        if code not in DTYPES:
            raise fail(f"field {fname!r} has unknown dtype code {code}")
        if fname in header:
            raise fail(f"duplicate field {fname!r}")
        header[fname] = (DTYPES[code], tuple(int(e) for e in shape), int(offset))

    # Payloads are checked only once the whole header has been read, so that a file cut inside
    # its header is reported as such.
    fields: dict[str, np.ndarray] = {}
    for fname, (dtype, shape, offset) in header.items():
        count = int(np.prod(shape, dtype=np.uint64)) if shape else 1
        end = offset + count * dtype.itemsize
        if offset < pos or end > len(buf):
            raise fail(f"truncated payload: field {fname!r} needs bytes {offset}..{end}, "
                       f"file has {len(buf)} (header ends at {pos})")
        arr = np.frombuffer(buf, dtype=dtype, count=count, offset=offset).reshape(shape)
        fields[fname] = arr.astype(dtype.newbyteorder("="), copy=False)
    return fields
