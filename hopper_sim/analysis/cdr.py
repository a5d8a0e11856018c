"""Vectorised CDR field extraction: one walk of a template message, then numpy gathers.

Every topic hopper_sim records has a fixed layout (fixed strings, fixed array
lengths), so its messages differ only in numeric fields.  :func:`walk` locates
each primitive of one message (paths such as ``pose.pose.position.x`` or
``position[1]``) and the *structural* bytes that decide the layout: the CDR
header, string and sequence length prefixes and string contents (frame ids,
joint names).  :func:`extract` then reads each wanted field of all messages of
the same size whose structural bytes equal the template's with one numpy gather
per field; any other message (another size, other joint names, other
endianness) goes through ``typestore.deserialize_cdr`` and is read by the same
paths resolved on the message object.  The result is the same either way.
"""
from __future__ import annotations

import re
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys.base import Nodetype

_PRIM = {"bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1",
         "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4", "int64": "i8",
         "uint64": "u8", "float32": "f4", "float64": "f8"}


class LayoutError(ValueError):
    """The bytes do not parse as the message type."""


@dataclass(frozen=True)
class Layout:
    """Where each primitive of one message type lies, valid for messages like the template."""

    msgtype: str
    size: int
    little: bool
    prims: dict[str, tuple[int, np.dtype]]   #: path -> (byte offset in the message, dtype)
    sig_offsets: np.ndarray                  #: offsets of the structural bytes
    sig_bytes: np.ndarray                    #: their template values (uint8)


def _align(pos: int, n: int) -> int:
    # CDR aligns relative to the end of the 4-byte encapsulation header
    return 4 + (((pos - 4) + n - 1) // n) * n


class _Walker:
    def __init__(self, typestore: Any, raw: bytes | memoryview, little: bool) -> None:
        self.ts = typestore
        self.raw = raw
        self.end = "<" if little else ">"
        self.u32 = struct.Struct(self.end + "I").unpack_from
        self.prims: dict[str, tuple[int, np.dtype]] = {}
        self.sig: list[int] = [0, 1, 2, 3]

    def length(self, pos: int) -> int:
        if pos + 4 > len(self.raw):
            raise LayoutError("message ends inside a length prefix")
        self.sig.extend(range(pos, pos + 4))
        return self.u32(self.raw, pos)[0]

    def message(self, msgtype: str, pos: int, prefix: str) -> int:
        for name, (ntype, detail) in self.ts.fielddefs[msgtype][1]:
            pos = self.field(ntype, detail, pos, prefix + name)
        return pos

    def field(self, ntype: int, detail: Any, pos: int, path: str) -> int:
        if ntype == Nodetype.NAME:
            return self.message(detail, pos, path + ".")
        if ntype == Nodetype.BASE:
            typ = detail[0]
            if typ == "string":
                pos = _align(pos, 4)
                n = self.length(pos)
                if pos + 4 + n > len(self.raw):
                    raise LayoutError(f"{path}: string runs past the message end")
                self.sig.extend(range(pos + 4, pos + 4 + n))
                return pos + 4 + n
            if typ not in _PRIM:
                raise LayoutError(f"{path}: unsupported type {typ}")
            dt = np.dtype(self.end + _PRIM[typ])
            pos = _align(pos, dt.itemsize)
            if pos + dt.itemsize > len(self.raw):
                raise LayoutError(f"{path}: field runs past the message end")
            self.prims[path] = (pos, dt)
            return pos + dt.itemsize
        if ntype == Nodetype.ARRAY:
            (sub_t, sub_d), count = detail
            for i in range(count):
                pos = self.field(sub_t, sub_d, pos, f"{path}[{i}]")
            return pos
        if ntype == Nodetype.SEQUENCE:
            (sub_t, sub_d), _bound = detail
            pos = _align(pos, 4)
            count = self.length(pos)
            pos += 4
            if count > len(self.raw):
                raise LayoutError(f"{path}: sequence length {count} exceeds the message")
            for i in range(count):
                pos = self.field(sub_t, sub_d, pos, f"{path}[{i}]")
            return pos
        raise LayoutError(f"{path}: unknown node type {ntype}")


def walk(typestore: Any, msgtype: str, raw: bytes | memoryview) -> Layout:
    """The layout of ``raw`` (one CDR message of ``msgtype``, with its 4-byte header)."""
    if len(raw) < 4:
        raise LayoutError("message shorter than the CDR header")
    kind = raw[1]
    if kind not in (0, 1) or raw[0] != 0:
        raise LayoutError(f"unsupported CDR encapsulation {bytes(raw[:2]).hex()}")
    w = _Walker(typestore, raw, little=bool(kind == 1))
    w.message(msgtype, 4, "")
    sig = np.array(w.sig, dtype=np.int64)
    return Layout(msgtype, len(raw), kind == 1, w.prims, sig,
                  np.frombuffer(bytes(raw), np.uint8)[sig].copy())


def gather(buf: np.ndarray, starts: np.ndarray, offset: int, dtype: np.dtype) -> np.ndarray:
    """Values of ``dtype`` at ``starts + offset`` of the uint8 buffer (one numpy gather)."""
    size = dtype.itemsize
    pos = starts + offset
    if size == 1:
        return buf[pos].view(dtype)
    return buf[pos[:, None] + np.arange(size)].view(dtype).reshape(-1)


_INDEX = re.compile(r"(\w+)(?:\[(\d+)\])?")


def resolve(obj: Any, path: str) -> Any:
    """The value at a walker path (``a.b[2].c``) of a deserialized message."""
    for part in path.split("."):
        m = _INDEX.fullmatch(part)
        if m is None:
            raise KeyError(path)
        obj = getattr(obj, m.group(1))
        if m.group(2) is not None:
            obj = obj[int(m.group(2))]
    return obj


#: message -> {output name: walker path, or None when the message lacks it}
PathFn = Callable[[Any], Mapping[str, str | None]]


def extract(typestore: Any, msgtype: str, buf: np.ndarray, starts: np.ndarray,
            sizes: np.ndarray, paths_of: PathFn, dtypes: Mapping[str, str]
            ) -> tuple[dict[str, np.ndarray], int]:
    """Fields of the messages at ``buf[starts[i]:starts[i] + sizes[i]]``.

    ``paths_of(msg)`` names, for a deserialized message, the walker path of every
    output field.  The template is the first message of the most common size; it
    is deserialized once to fix the fast layout.  Output arrays have ``dtypes``; a
    field a message lacks is NaN (floats) or 0.  Returns the arrays and the number
    of messages that took the slow (typestore) path.
    """
    n = len(starts)
    out = {k: np.zeros(n, dtype=dt) if np.dtype(dt).kind in "iub" else np.full(n, np.nan, dt)
           for k, dt in dtypes.items()}
    if n == 0:
        return out, 0
    slow = np.ones(n, dtype=bool)
    values, counts = np.unique(sizes, return_counts=True)
    first = int(np.argmax(sizes == values[np.argmax(counts)]))
    traw = bytes(buf[starts[first]:starts[first] + sizes[first]])
    try:
        layout: Layout | None = walk(typestore, msgtype, traw)
        tpaths = dict(paths_of(typestore.deserialize_cdr(traw, msgtype)))
    except Exception:
        layout = None
    if layout is not None:
        idx = np.flatnonzero(sizes == layout.size)
        sig = buf[starts[idx, None] + layout.sig_offsets]
        idx = idx[(sig == layout.sig_bytes).all(axis=1)]
        fast_starts = starts[idx]
        for name, path in tpaths.items():
            if path is not None and name in out:
                off, dt = layout.prims[path]
                out[name][idx] = gather(buf, fast_starts, off, dt)
        slow[idx] = False
    n_slow = int(slow.sum())
    for i in np.flatnonzero(slow):
        msg = typestore.deserialize_cdr(bytes(buf[starts[i]:starts[i] + sizes[i]]), msgtype)
        for name, path in paths_of(msg).items():
            if path is not None and name in out:
                out[name][i] = resolve(msg, path)
    return out, n_slow


def joint_paths(names: Sequence[str], wanted: Mapping[str, tuple[str, str]],
                msg: Any) -> dict[str, str | None]:
    """Paths for JointState fields by joint name: ``wanted[out] = (joint, array)``.

    ``array`` is position, velocity or effort; a joint that is absent, or an array
    shorter than the name list, gives None (the field is then NaN).
    """
    out: dict[str, str | None] = {}
    index = {n: i for i, n in enumerate(names)}
    for key, (joint, array) in wanted.items():
        i = index.get(joint)
        seq = getattr(msg, array)
        out[key] = f"{array}[{i}]" if i is not None and i < len(seq) else None
    return out
