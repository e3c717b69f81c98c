"""JSON encoding of log payloads: compact, strict JSON, tolerant of numpy and of non-finite floats.

This is on the recorder's hot path, so the common case (plain dicts of str/int/float/list) goes
straight through `json.dumps`; only a payload that holds NaN/inf or a key json refuses takes the
slower sanitising walk. NaN and +-inf become null because strict JSON (and Foxglove, and ajv) has
no literal for them.
"""

from __future__ import annotations

import base64
import enum
import json
import logging
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

_log = logging.getLogger(__name__)

_COMPACT = (",", ":")
_warned_types: set[type] = set()


def _plain(obj: Any) -> Any:
    """Turn one non-JSON object into a JSON-able one (numpy, enums, paths, sets, bytes)."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, enum.Enum):
        # py_trees' Status is an Enum whose value is the name we log ("SUCCESS", ...)
        return obj.value
    if isinstance(obj, (set, frozenset)):
        return sorted(obj, key=repr)
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(obj)).decode("ascii")
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    # A log should never crash the run it records: keep a readable trace and say so once per type.
    if type(obj) not in _warned_types:
        _warned_types.add(type(obj))
        _log.warning("logging %s values as their repr(); give them a JSON form", type(obj).__name__)
    return repr(obj)


def _key(key: Any) -> str:
    """A JSON object key: numpy scalars and enums by value, everything else by its str()."""
    if isinstance(key, str):
        return key
    if isinstance(key, (np.generic, enum.Enum)):
        return _key(_plain(key))
    if isinstance(key, bool) or key is None:
        return json.dumps(key)  # as json.dumps itself spells such keys: "true", "null"
    return str(key)


def sanitise(obj: Any) -> Any:
    """A copy of `obj` made only of JSON types; NaN/inf floats become None, odd keys become strings."""
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {_key(k): sanitise(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [sanitise(v) for v in obj]
    plain = _plain(obj)
    if isinstance(plain, str):
        return plain
    return sanitise(plain)


def encode(payload: Any) -> bytes:
    """Compact UTF-8 JSON of `payload` (a dict of JSON-able values, numpy allowed; NaN/inf -> null)."""
    try:
        return _FAST.encode(payload).encode()
    except (ValueError, TypeError):
        # ValueError: a non-finite float; TypeError: a key json.dumps does not accept
        return _STRICT.encode(sanitise(payload)).encode()


# Built once: json.dumps with non-default options would build a new encoder on every call.
_FAST = json.JSONEncoder(separators=_COMPACT, allow_nan=False, default=_plain)
_STRICT = json.JSONEncoder(separators=_COMPACT, allow_nan=False)
