"""The payload encoding: strict compact JSON whatever numbers and numpy values come in."""

from __future__ import annotations

import enum
import json
import math
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from logs.jsonenc import encode, sanitise


def _strict_loads(data: bytes) -> object:
    def refuse(name: str) -> object:
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(data, parse_constant=refuse)


def _expected(value: object) -> object:
    """What a value should read back as: finite floats as themselves, NaN/inf as None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _expected(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_expected(v) for v in value]
    return value


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
payloads = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=20,
)


@given(payloads)
def test_any_json_like_value_round_trips_with_nan_as_null(value: object) -> None:
    assert _strict_loads(encode({"v": value})) == {"v": _expected(value)}


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=6))
def test_numpy_float32_arrays(values: list[float]) -> None:
    array = np.array(values, dtype=np.float32)
    decoded = _strict_loads(encode({"a": array}))
    assert decoded == {"a": [_expected(float(v)) for v in array]}


@given(st.integers(min_value=-(2**31), max_value=2**31 - 1), st.floats(allow_nan=True, width=32))
def test_numpy_scalars(i: int, f: float) -> None:
    decoded = _strict_loads(
        encode({"i": np.int32(i), "f": np.float32(f), "b": np.bool_(True), "u": np.uint8(7)})
    )
    assert decoded == {"i": i, "f": _expected(float(np.float32(f))), "b": True, "u": 7}


def test_numpy_keys_enums_paths_sets_bytes() -> None:
    class Status(enum.Enum):
        SUCCESS = "SUCCESS"

    payload = {
        np.int64(3): "int key",
        2.5: "float key",
        True: "bool key",
        "status": Status.SUCCESS,
        "path": Path("/tmp/x"),
        "set": {2, 1},
        "raw": b"\x00\xff",
        "matrix": np.eye(2),
        "nan64": np.float64("nan"),
    }
    decoded = _strict_loads(encode(payload))
    assert decoded == {
        "3": "int key",
        "2.5": "float key",
        "true": "bool key",
        "status": "SUCCESS",
        "path": "/tmp/x",
        "set": [1, 2],
        "raw": "AP8=",
        "matrix": [[1.0, 0.0], [0.0, 1.0]],
        "nan64": None,
    }


def test_unknown_objects_are_logged_as_repr_not_raised() -> None:
    class Thing:
        def __repr__(self) -> str:
            return "<thing>"

    assert _strict_loads(encode({"x": Thing(), "y": [float("inf")]})) == {"x": "<thing>", "y": [None]}


def test_encoding_is_compact() -> None:
    assert encode({"a": [1, 2], "b": "c"}) == b'{"a":[1,2],"b":"c"}'


def test_sanitise_leaves_plain_values_alone() -> None:
    value = {"a": [1, "x", None, True, 1.5]}
    assert sanitise(value) == value
