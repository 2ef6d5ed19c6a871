"""Exact serialization of FMU states: trees of dicts, lists, tuples, scalars and numpy
arrays (no pickle), and the copy-on-write rule for the arrays a model shares with its state.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from typing import Any

import numpy as np

_MAGIC = b"TTBI-FMU-STATE-1\n"


def encode_state(tree: Any) -> bytes:
    """Serialize a state tree exactly: dicts, lists, tuples, None, bool, int, float, str,
    numpy scalars and numeric/bool numpy arrays.

    Layout: magic, u64 length of a JSON header, the header (the tree with arrays replaced by
    ``{"__array__": k}``, tuples by ``{"__tuple__": [...]}``, dicts with non-string keys by
    ``{"__items__": [[k, v], ...]}``, plus dtype and shape of each array), then the raw
    C-order bytes of each array. Floats go through ``repr`` (round-trips exactly, NaN and
    infinities included).
    """
    arrays: list[np.ndarray] = []

    def enc(o: Any) -> Any:
        if o is None or isinstance(o, (bool, str)):
            return o
        if isinstance(o, (int, float)):
            return o
        if isinstance(o, np.generic):
            return enc(o.item())
        if isinstance(o, np.ndarray):
            if o.dtype.hasobject or o.dtype.kind not in "biufc":
                raise TypeError(f"cannot serialize an array of dtype {o.dtype}")
            arrays.append(np.ascontiguousarray(o))
            return {"__array__": len(arrays) - 1}
        if isinstance(o, tuple):
            return {"__tuple__": [enc(x) for x in o]}
        if isinstance(o, list):
            return [enc(x) for x in o]
        if isinstance(o, Mapping):
            if all(isinstance(k, str) and not k.startswith("__") for k in o):
                return {k: enc(v) for k, v in o.items()}
            return {"__items__": [[enc(k), enc(v)] for k, v in o.items()]}
        raise TypeError(f"cannot serialize a {type(o).__name__} in an FMU state")

    body = enc(tree)
    head = json.dumps({"body": body, "arrays": [[a.dtype.str, list(a.shape)] for a in arrays]},
                      separators=(",", ":")).encode()
    return b"".join([_MAGIC, struct.pack("<Q", len(head)), head]
                    + [a.tobytes() for a in arrays])


def decode_state(data: bytes) -> Any:
    """Inverse of :func:`encode_state` (arrays come back writable, same dtype and shape)."""
    data = bytes(data)
    if not data.startswith(_MAGIC):
        raise ValueError("not a serialized ttbi-cosim FMU state")
    p = len(_MAGIC)
    (n,) = struct.unpack_from("<Q", data, p)
    p += 8
    meta = json.loads(data[p:p + n].decode())
    p += n
    arrays = []
    for dtype, shape in meta["arrays"]:
        dt = np.dtype(dtype)
        count = int(np.prod(shape, dtype=np.int64))
        arrays.append(np.frombuffer(data, dt, count, p).reshape(shape).copy())
        p += count * dt.itemsize
    if p != len(data):
        raise ValueError("serialized FMU state has a wrong length")

    def dec(o: Any) -> Any:
        if isinstance(o, list):
            return [dec(x) for x in o]
        if isinstance(o, dict):
            if "__array__" in o:
                return arrays[o["__array__"]]
            if "__tuple__" in o:
                return tuple(dec(x) for x in o["__tuple__"])
            if "__items__" in o:
                return {dec(k): dec(v) for k, v in o["__items__"]}
            return {k: dec(v) for k, v in o.items()}
        return o

    return dec(meta["body"])
