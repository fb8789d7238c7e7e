"""A Parquet writer for a run's flat float64 columns, without pyarrow.

Importing pyarrow costs a run about 67 MB of memory, over a third of its peak, for a file
this simple: one row group, one uncompressed PLAIN page per column of raw little-endian
doubles (bit for bit what the run computed), and the footer's Thrift-compact metadata.
Each column's unit goes in the footer's ``ARROW:schema`` (the serialized Arrow schema that
pyarrow reads back as each field's ``unit`` metadata) and, for other readers, in a
``units`` key holding a JSON object.
"""

import base64
import json
import struct

import numpy as np

from .._version import __version__
from ..errors import ParameterError

__all__ = ["write_parquet"]

# Thrift compact protocol's type codes and Parquet's enums (parquet.thrift).
_I32, _I64, _BINARY, _LIST, _STRUCT = 5, 6, 8, 9, 12
_DOUBLE, _REQUIRED, _PLAIN, _RLE, _UNCOMPRESSED, _DATA_PAGE = 5, 0, 0, 3, 0, 0


def write_parquet(path, columns: dict, units: dict) -> None:
    """Write float64 ``columns`` of one length to ``path`` as a Parquet file with their units.

    Parameters
    ----------
    path : path-like
        The file to write (replaced).
    columns : dict
        Column name -> 1-D array, written as float64 (required, non-null fields).
    units : dict
        Column name -> unit; ``"1"`` for a column it lacks.

    Raises
    ------
    ParameterError
        When a column is not 1-D or its length differs from the first column's.
    """
    arrays = {name: np.ascontiguousarray(values, dtype="<f8") for name, values in columns.items()}
    rows = len(next(iter(arrays.values()))) if arrays else 0
    for name, data in arrays.items():
        if data.ndim != 1 or len(data) != rows:
            raise ParameterError(f"{path}: column {name!r} has shape {data.shape}, expected "
                                 f"({rows},) as the first column")
    chunks, offset = [], 4
    with open(path, "wb") as f:
        f.write(b"PAR1")
        for name, data in arrays.items():
            header = _struct([(1, _I32, _DATA_PAGE), (2, _I32, data.nbytes),
                              (3, _I32, data.nbytes),
                              (5, _STRUCT, [(1, _I32, rows), (2, _I32, _PLAIN),
                                            (3, _I32, _RLE), (4, _I32, _RLE)])])
            f.write(header)
            f.write(memoryview(data).cast("B"))
            chunks.append(_column_chunk(name, rows, offset, len(header) + data.nbytes))
            offset += len(header) + data.nbytes
        unit = {name: str(units.get(name, "1")) for name in arrays}
        footer = _struct([
            (1, _I32, 2),
            (2, _LIST, (_STRUCT, [[(4, _BINARY, "schema"), (5, _I32, len(arrays))]]
                        + [[(1, _I32, _DOUBLE), (3, _I32, _REQUIRED), (4, _BINARY, name)]
                           for name in arrays])),
            (3, _I64, rows),
            (4, _LIST, (_STRUCT, [[(1, _LIST, (_STRUCT, chunks)), (2, _I64, offset - 4),
                                   (3, _I64, rows), (5, _I64, 4), (6, _I64, offset - 4)]])),
            (5, _LIST, (_STRUCT, [[(1, _BINARY, "ARROW:schema"),
                                   (2, _BINARY, _arrow_schema(unit))],
                                  [(1, _BINARY, "units"), (2, _BINARY, json.dumps(unit))]])),
            (6, _BINARY, f"itsense-cosim version {__version__}")])
        f.write(footer + struct.pack("<I", len(footer)) + b"PAR1")


def _column_chunk(name: str, rows: int, offset: int, size: int) -> list:
    """The ColumnChunk of the column ``name``: ``size`` bytes (page header included) from
    byte ``offset``."""
    return [(2, _I64, offset),
            (3, _STRUCT, [(1, _I32, _DOUBLE), (2, _LIST, (_I32, [_PLAIN])),
                          (3, _LIST, (_BINARY, [name])), (4, _I32, _UNCOMPRESSED),
                          (5, _I64, rows), (6, _I64, size), (7, _I64, size),
                          (9, _I64, offset)])]


# -- Thrift compact protocol ----------------------------------------------------------------
def _varint(n: int) -> bytes:
    out = bytearray()
    while n > 0x7F:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _struct(fields) -> bytes:
    """A struct from its ``(field id, type, value)`` in increasing ids (all below 16)."""
    out, last = bytearray(), 0
    for field_id, kind, value in fields:
        out.append((field_id - last) << 4 | kind)
        out += _value(kind, value)
        last = field_id
    return bytes(out + b"\0")


def _value(kind: int, value) -> bytes:
    """An integer (zigzag varint), a string, a struct's fields or a list ``(type, items)``."""
    if kind in (_I32, _I64):
        return _varint(value << 1 ^ value >> 63)
    if kind == _BINARY:
        data = value.encode() if isinstance(value, str) else value
        return _varint(len(data)) + data
    if kind == _STRUCT:
        return _struct(value)
    item_kind, items = value
    head = (bytes([len(items) << 4 | item_kind]) if len(items) < 15
            else bytes([0xF0 | item_kind]) + _varint(len(items)))
    return head + b"".join(_value(item_kind, item) for item in items)


# -- Arrow schema (an IPC message, a flatbuffer; format/Schema.fbs and Message.fbs) --------
def _arrow_schema(units: dict) -> str:
    """The Arrow schema of non-null float64 fields, each with its ``unit`` metadata, as the
    base64 of an encapsulated IPC message (what pyarrow writes as ``ARROW:schema``)."""
    fields = [{0: name, 2: ("<B", 3), 3: {0: ("<h", 2)}, 5: [], 6: [{0: "unit", 1: unit}]}
              for name, unit in units.items()]  # type FloatingPoint, precision DOUBLE
    buf = bytearray(4)
    struct.pack_into("<I", buf, 0, _fb_table(buf, {0: ("<h", 4), 1: ("<B", 1),
                                                   2: {1: fields}}))  # V5, a Schema
    buf += bytes(-len(buf) % 8)
    return base64.b64encode(struct.pack("<Ii", 0xFFFFFFFF, len(buf)) + buf).decode()


def _fb_table(buf: bytearray, fields: dict) -> int:
    """Append the table of ``{slot: value}`` (its vtable first, every field in 4 bytes, its
    children after it) and return its position."""
    slots = sorted(fields)
    vtable = [4 + 2 * (slots[-1] + 1), 4 + 4 * len(slots)] + [0] * (slots[-1] + 1)
    for i, slot in enumerate(slots):
        vtable[2 + slot] = 4 + 4 * i
    buf += bytes(len(buf) % 2)
    vtable_at = len(buf)
    buf += struct.pack(f"<{len(vtable)}H", *vtable)
    buf += bytes(-len(buf) % 4)
    table_at = len(buf)
    buf += struct.pack("<i", table_at - vtable_at) + bytes(4 * len(slots))
    for i, slot in enumerate(slots):
        at, value = table_at + 4 + 4 * i, fields[slot]
        if isinstance(value, tuple):
            struct.pack_into(value[0], buf, at, value[1])
        else:
            struct.pack_into("<I", buf, at, _fb_object(buf, value) - at)
    return table_at


def _fb_object(buf: bytearray, value) -> int:
    """Append a string, a vector of tables or a table and return its position."""
    if isinstance(value, dict):
        return _fb_table(buf, value)
    buf += bytes(-len(buf) % 4)
    at = len(buf)
    if isinstance(value, str):
        data = value.encode()
        buf += struct.pack("<I", len(data)) + data + b"\0"
        return at
    buf += struct.pack("<I", len(value)) + bytes(4 * len(value))
    for i, item in enumerate(value):
        slot = at + 4 + 4 * i
        struct.pack_into("<I", buf, slot, _fb_object(buf, item) - slot)
    return at
