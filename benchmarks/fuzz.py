"""Fuzzing the config loader and `cell replay`: bad input ends in a clean error, never a traceback or a hang.

    python benchmarks/fuzz.py config [--cases N] [--run-cases K] [--hypothesis H] [--seed S] [--workers W]
    python benchmarks/fuzz.py replay [--cases N] [--base FILE.mcap] [--seed S] [--workers W]
    python benchmarks/fuzz.py all    (both, defaults: 10,000 cases each)
    python benchmarks/fuzz.py config --case I [--write FILE]    (re-run one case, keep its input)

config: each case is one TOML file from a seeded generator (families: valid structure with wrong types,
    out-of-range / NaN / inf / huge numbers, unknown sections and keys, deep nesting, empty and unicode
    strings, broken syntax, binary garbage, character-level mutations of a valid config, odd paths), plus
    H documents drawn by hypothesis (`toml_documents()`, also used by tests/cell/test_fuzz_config.py).
    Checked: `load_config` returns a CellConfig or raises ConfigError naming the file; `cell tree
    --config F` (in-process) exits 0 when the loader accepted F and 2 otherwise, with one "cell: error:"
    line naming F and no traceback. K cases more go through `cell run --config F` (config fuzzed where
    a run stays short: [run] faults, calibration_file, ..., max_sim_time_s pinned to 1 s): exit 0, 1 or
    2, no traceback, no log left behind after exit 2 and a complete log after 0/1.
replay: each case is one file made from a real log (`cell run --seed 1`, made once) or a synthetic run
    (logs.testing): truncated, bytes flipped, ranges zeroed / duplicated / deleted, garbage inserted,
    record opcodes and lengths damaged, logs spliced, payloads mutated and the log rewritten as a valid
    MCAP, foreign files (text, PNG, zip, gzip, JSON, random), empty, missing, a directory. Checked:
    `read_log` + `analyse` + `format_summary` + `state_at_tick` succeed or raise LogError naming the
    file; `cell replay F` (--json, plain, --at-tick, --at-time) exits 0 or 2 as the direct read says,
    prints valid JSON after --json and no traceback.

Every case runs in a worker process (W of them) with a per-case timer: a case over 2 s is a BUG (a hang),
and the parent kills a worker whose case is not back after --kill-s. A case is "ok" (accepted), "error"
(refused cleanly) or "BUG" (anything else); each BUG is grouped by a signature (exception and the
innermost frame of the project and overall) and its input kept under --repro-dir. Prints a table and
writes benchmarks/results/fuzz.json.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import copy
import gzip
import io
import json
import logging
import math
import multiprocessing
import os
import platform
import random
import re
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
import zipfile
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RESULTS = Path(__file__).resolve().parent / "results" / "fuzz.json"
SLOW_S = 2.0  # a case slower than this is a hang
KILL_S = 60.0  # a worker whose case is not back by then is killed
MEMORY_LIMIT_BYTES = 6 << 30  # per worker (RLIMIT_AS): a runaway allocation is a MemoryError, not the OOM killer
MAX_MESSAGE_CHARS = 2000  # a longer "clear message" is not one (it is the input, echoed)
PROJECT_DIRS = ("cell", "logs", "behaviors", "devices", "perception")

# ================================================================================================
# TOML text from Python values
# ================================================================================================


class Raw(str):
    """TOML text written as is (a literal no Python value gives: 5,000 digits, 1e400, a date, junk)."""


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_string(text: str) -> str:
    out = []
    for ch in text:
        code = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_string(key)


def toml_value(value: Any) -> str:
    """One TOML value (dicts inline)."""
    if isinstance(value, Raw):
        return str(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value if v is not None) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{toml_key(str(k))} = {toml_value(v)}" for k, v in value.items()
                               if v is not None) + "}"
    raise TypeError(f"no TOML for {type(value).__name__}")


def toml_dumps(doc: dict[str, Any]) -> str:
    """A TOML document: scalars first, then one [table] per nested dict (dicts in lists stay inline)."""
    lines: list[str] = []

    def table(prefix: list[str], data: dict[str, Any]) -> None:
        data = {k: v for k, v in data.items() if v is not None}  # TOML has no null: a None is left out
        scalars = [(k, v) for k, v in data.items() if not (isinstance(v, dict) and not isinstance(v, Raw))]
        tables = [(k, v) for k, v in data.items() if isinstance(v, dict) and not isinstance(v, Raw)]
        if prefix and (scalars or not tables):
            lines.append("[" + ".".join(toml_key(p) for p in prefix) + "]")
        for key, value in scalars:
            lines.append(f"{toml_key(str(key))} = {toml_value(value)}")
        for key, value in tables:
            table([*prefix, str(key)], value)

    table([], doc)
    return "\n".join(lines) + "\n"


# ================================================================================================
# Config cases
# ================================================================================================


@dataclass(frozen=True)
class ConfigLimits:
    """Bounds of the generated inputs (the tests lower them to stay off the bugs already reported)."""

    max_depth: int = 3000  # nesting of arrays / inline tables
    max_digits: int = 6000  # digits of an integer literal
    max_string: int = 10_000  # characters of a string value


def default_config_dict() -> dict[str, Any]:
    from cell.config import CellConfig

    return CellConfig().model_dump(mode="json")


def _leaves(data: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    if isinstance(data, dict):
        for key, value in data.items():
            yield from _leaves(value, (*prefix, key))
    else:
        yield prefix, data


def _tables(data: Any, prefix: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], dict[str, Any]]]:
    if isinstance(data, dict):
        yield prefix, data
        for key, value in data.items():
            yield from _tables(value, (*prefix, key))


def _set(data: dict[str, Any], path: tuple[Any, ...], value: Any) -> None:
    node = data
    for part in path[:-1]:
        node = node.setdefault(part, {})
    node[path[-1]] = value


def _del(data: dict[str, Any], path: tuple[Any, ...]) -> None:
    node = data
    for part in path[:-1]:
        node = node[part]
    del node[path[-1]]


_UNICODE = ["µm", "😀", "Ω", "\u200b", "\ufeff", "日本語", "e\u0301", "\u202e", "ß", "\U0010ffff"]
_WEIRD_STRINGS = ["", " ", "nan", "inf", "1.0", "true", "null", "none", "None", "-", "[]", "{}", "\\", "'", "#",
                  "\t", "\n", "x" * 300, "../../etc/passwd", "/dev/null", "C:\\con", "stain",
                  "ltmi-dropout@40", "stage-stall@30:w4"]


def huge_int_literal(rng: random.Random, limits: ConfigLimits) -> Raw:
    digits = rng.choice([19, 20, 40, 309, 310, 400, 1000, 4300, 4301, 5000, limits.max_digits])
    digits = max(1, min(digits, limits.max_digits))
    body = rng.choice("123456789") + "".join(rng.choice("0123456789") for _ in range(digits - 1))
    return Raw(("-" if rng.random() < 0.3 else "") + body)


def weird_number(rng: random.Random, limits: ConfigLimits, like: float | None = None) -> Any:
    choices: list[Callable[[], Any]] = [
        lambda: math.nan, lambda: math.inf, lambda: -math.inf, lambda: -0.0, lambda: 0, lambda: 0.0,
        lambda: -1, lambda: 1e308, lambda: -1e308, lambda: 5e-324, lambda: 1e-300, lambda: 2**63 - 1,
        lambda: -(2**63), lambda: 2**64, lambda: rng.uniform(-1e6, 1e6), lambda: rng.randint(-10**6, 10**6),
        lambda: Raw("1e400"), lambda: Raw("-1e400"), lambda: Raw("+nan"), lambda: Raw("-nan"),
        lambda: Raw("0x" + "f" * rng.randint(1, 40)), lambda: Raw("0o777"), lambda: Raw("0b1010"),
        lambda: Raw("1_000"), lambda: Raw("1." + "0" * rng.randint(1, 5000)),
        lambda: huge_int_literal(rng, limits),
    ]
    if like is not None and isinstance(like, (int, float)) and not isinstance(like, bool):
        choices += [lambda: -like, lambda: like * 1e6, lambda: like * 1e-6, lambda: like * (1 + 1e-12),
                    lambda: like * (1 - 1e-12), lambda: like + 1, lambda: int(like), lambda: float(like) + 0.5]
    return rng.choice(choices)()


def weird_value(rng: random.Random, limits: ConfigLimits, like: Any = None, depth: int = 0) -> Any:
    roll = rng.random()
    if roll < 0.35:
        return weird_number(rng, limits, like if isinstance(like, (int, float)) else None)
    if roll < 0.55:
        return rng.choice([*_WEIRD_STRINGS, *_UNICODE, "".join(rng.choice(_UNICODE) for _ in range(5)),
                           "a" * limits.max_string])
    if roll < 0.62:
        return rng.choice([True, False])
    if roll < 0.70:
        return Raw(rng.choice(["1979-05-27T07:32:00Z", "1979-05-27", "07:32:00", "1979-05-27T07:32:00.999999"]))
    if roll < 0.85 and depth < 3:
        n = rng.choice([0, 1, 2, 3, 4, 10])
        if isinstance(like, list) and rng.random() < 0.5:
            n = max(0, len(like) + rng.choice([-1, 1]))
        return [weird_value(rng, limits, None, depth + 1) for _ in range(n)]
    if roll < 0.92 and depth < 3:
        return {rng.choice(["a", "kp", "x", "", "run"]): weird_value(rng, limits, None, depth + 1)}
    return deep_value(rng, limits)


def deep_value(rng: random.Random, limits: ConfigLimits) -> Raw:
    depth = rng.choice([2, 10, 50, 100, 200, 300, 400, 500, 1000, 3000])
    depth = max(1, min(depth, limits.max_depth))
    if rng.random() < 0.6:
        return Raw("[" * depth + "1" + "]" * depth)
    return Raw("{a = " * depth + "1" + "}" * depth)


def _sparse(rng: random.Random, data: dict[str, Any]) -> dict[str, Any]:
    """A config naming only a few keys, as people write them."""
    leaves = list(_leaves(data))
    keep = rng.sample(leaves, k=min(len(leaves), rng.choice([1, 2, 3, 5, 10, len(leaves)])))
    out: dict[str, Any] = {}
    for path, value in keep:
        node = out
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = value
    return out


def _fam_wrong_values(rng: random.Random, limits: ConfigLimits) -> bytes:
    data = _sparse(rng, default_config_dict()) if rng.random() < 0.7 else default_config_dict()
    leaves = list(_leaves(data))
    for _ in range(rng.choice([1, 1, 1, 2, 3, 5])):
        path, value = rng.choice(leaves)
        _set(data, path, weird_value(rng, limits, value))
    return toml_dumps(data).encode("utf-8", "surrogatepass")


def _fam_structure(rng: random.Random, limits: ConfigLimits) -> bytes:
    """Unknown sections and keys, sections that are not tables, keys deleted or renamed, tuples resized."""
    data = _sparse(rng, default_config_dict()) if rng.random() < 0.5 else default_config_dict()
    for _ in range(rng.choice([1, 2, 3])):
        tables = list(_tables(data))
        prefix, table = rng.choice(tables)
        op = rng.randrange(7)
        if op == 0:
            table[rng.choice(["unknown", "kP", "Kp", "run", "sim", "", " ", "µ", "tick_s ", "__class__"])] = (
                weird_value(rng, limits))
        elif op == 1:
            data[rng.choice(["extra", "Run", "control.attitude", "calibration", "sim2"])] = {"x": 1}
        elif op == 2 and table:
            key = rng.choice(list(table))
            table[key] = rng.choice([1, "run", [], [{}], True, math.nan])  # a section or value as a scalar
        elif op == 3 and table:
            key = rng.choice(list(table))
            value = table.pop(key)
            table[key.upper() if rng.random() < 0.5 else key + "_"] = value
        elif op == 4 and table:
            del table[rng.choice(list(table))]
        elif op == 5:
            lists = [(p, v) for p, v in _leaves(data) if isinstance(v, list)]
            if lists:
                path, value = rng.choice(lists)
                _set(data, path, value + value[:1] if rng.random() < 0.5 else value[:-1])
        else:
            if prefix:
                _set(data, prefix, [dict(table)])  # a table as an array of tables
    return toml_dumps(data).encode()


def _fam_deep(rng: random.Random, limits: ConfigLimits) -> bytes:
    where = rng.choice(["process.cure_time_s", "run.faults", "x", "sim.parts.a_thickness_mm"])
    *table, key = where.split(".")
    head = f"[{'.'.join(table)}]\n" if table else ""
    if rng.random() < 0.2:
        depth = max(1, min(rng.choice([10, 100, 1000, 5000]), limits.max_depth * 10))
        return ("[" + ".".join(["a"] * depth) + "]\nx = 1\n").encode()  # dotted tables: not recursive
    return f"{head}{key} = {deep_value(rng, limits)}\n".encode()


def _fam_numbers(rng: random.Random, limits: ConfigLimits) -> bytes:
    data = _sparse(rng, default_config_dict())
    numeric = [(p, v) for p, v in _leaves(data) if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if not numeric:
        numeric = [(("process", "cure_time_s"), 10.5)]
    for _ in range(rng.choice([1, 2])):
        path, value = rng.choice(numeric)
        _set(data, path, weird_number(rng, limits, value))
    return toml_dumps(data).encode()


def _fam_strings(rng: random.Random, limits: ConfigLimits) -> bytes:
    value = rng.choice([*_WEIRD_STRINGS, *_UNICODE, "a" * limits.max_string])
    key = rng.choice(["run.calibration_file", "run.faults", "sim.placement.w1_start_z_reference",
                      "process.cure_time_s", "run.tick_s"])
    *table, name = key.split(".")
    if name == "faults":
        value = [value] * rng.choice([1, 2])
    return toml_dumps({table[0]: {name: value}} if len(table) == 1
                      else {table[0]: {table[1]: {name: value}}}).encode("utf-8", "surrogatepass")


_BROKEN = [
    "[run", "[run]]", "[[run]]\ntick_s = 0.1", "[run]\n[run]", "[run]\ntick_s = 0.1\ntick_s = 0.2", "= 1",
    "[run]\ntick_s =", "[run]\ntick_s = 0.1 0.2", 'a = "unclosed', "a = '''\nnever closed", 'a = "\\q"',
    'a = "\\uD800"', 'a = "\\U00110000"', "a = [1, 2", "a = {x = 1", "a = {x = 1,}", "a = 1979-13-45",
    "[process]\ncure_time_s = 1__0", "a.b = 1\na = 2", "[a]\nb = 1\n[a.b]\nc = 1", "[ run ]\ntick_s=0.1",
    "\x00", "a = 1\x00", "[run]\r\ntick_s = 0.1\r", "key with spaces = 1", "[run]\ntick_s = +inf",
    "[run]\nmax_sim_time_s = 1e400", "[run]\ntick_s = 0.1 # comment\n# [", "\"\" = 1", "[\"\"]\n\"\" = 2",
]


def _fam_broken(rng: random.Random, limits: ConfigLimits) -> bytes:
    text = rng.choice(_BROKEN)
    if rng.random() < 0.5:
        text = toml_dumps(_sparse(rng, default_config_dict())) + text
    return text.encode("utf-8", "surrogatepass")


def _png_bytes() -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    raw = b"".join(b"\x00" + bytes(range(8)) for _ in range(8))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 8, 8, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def _zip_bytes(name: str = "config.toml", data: bytes = b"[run]\ntick_s = 0.1\n") -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as archive:
        archive.writestr(name, data)
    return buf.getvalue()


def _fam_binary(rng: random.Random, limits: ConfigLimits) -> bytes:
    valid = toml_dumps(_sparse(rng, default_config_dict())).encode()
    op = rng.randrange(8)
    if op == 0:
        return rng.randbytes(rng.choice([1, 8, 100, 4096]))
    if op == 1:
        return valid + rng.randbytes(rng.randint(1, 64))
    if op == 2:
        return b"\xef\xbb\xbf" + valid  # UTF-8 BOM
    if op == 3:
        return "\ufeff".encode("utf-16") + valid.decode().encode("utf-16-le")
    if op == 4:
        return rng.choice([_png_bytes(), _zip_bytes(), gzip.compress(valid), b"\x89MCAP0\r\n" + rng.randbytes(64)])
    if op == 5:
        return valid.replace(b"=", b"=\x00", 1)
    if op == 6:
        return b"\xff\xfe\xfd" + valid
    return bytes(rng.choice([0x80, 0xC0, 0xED, 0xF5, 0x00]) for _ in range(rng.randint(1, 16)))


def _mutate_bytes(rng: random.Random, data: bytes, count: int) -> bytes:
    buf = bytearray(data)
    for _ in range(count):
        if not buf:
            buf.extend(rng.randbytes(1))
        i = rng.randrange(len(buf))
        op = rng.randrange(6)
        if op == 0:
            del buf[i]
        elif op == 1:
            buf.insert(i, buf[i])
        elif op == 2:
            buf[i] ^= 1 << rng.randrange(8)
        elif op == 3:
            buf.insert(i, ord(rng.choice('[]{}=".,\'#\n\\-+_:0123456789eE ')))
        elif op == 4:
            j = rng.randrange(len(buf))
            buf[i], buf[j] = buf[j], buf[i]
        else:
            j = min(len(buf), i + rng.randint(1, 40))
            buf[i:i] = buf[i:j]
    return bytes(buf)


def _fam_mutated(rng: random.Random, limits: ConfigLimits) -> bytes:
    """Character-level mutations of a valid config (drop, duplicate, flip, insert, swap)."""
    source = rng.choice([default_config_dict(), _sparse(rng, default_config_dict())])
    text = toml_dumps(source).encode()
    if rng.random() < 0.3:
        lines = text.split(b"\n")
        i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
        op = rng.randrange(3)
        if op == 0:
            lines.insert(j, lines[i])
        elif op == 1:
            lines[i], lines[j] = lines[j], lines[i]
        else:
            del lines[i]
        text = b"\n".join(lines)
    return _mutate_bytes(rng, text, rng.choice([1, 1, 2, 3, 5, 8]))


def _fam_valid(rng: random.Random, limits: ConfigLimits) -> bytes:
    """Documents of default values, in full or in part, and a file of the repository. Not all are accepted:
    a servo table naming only some of its fields is refused (kp, ki, period_s, tolerance, max_step have no
    default of their own)."""
    if rng.random() < 0.1:
        return (ROOT / "docs" / "strict-fallback.toml").read_bytes()
    return toml_dumps(_sparse(rng, default_config_dict())).encode()


_DRIVERS = ["sim", "serial-stage", "", "nonexistent", "SIM", "sim ", "serial_stage", "µ", "../sim"]
_DEVICE_KEYS = ["w1", "w4", "w5", "c1", "c2", "c3", "ltmi", "vacuum", "uv", "w9", "", "driver", "options", "extras"]


def _fam_devices(rng: random.Random, limits: ConfigLimits) -> bytes:
    """The [devices] section: drivers by name, their options, per-device overrides and extras."""
    def some(*choices: Any) -> Any:
        return rng.choice([*choices, weird_value(rng, limits)]) if rng.random() < 0.8 else weird_value(rng, limits)

    section: dict[str, Any] = {}
    if rng.random() < 0.8:
        section["driver"] = some(*_DRIVERS)
    if rng.random() < 0.4:
        section["options"] = some({"seed": weird_value(rng, limits)}, {"faults": ["stain"]}, {}, {"x": 1})
    for _ in range(rng.choice([0, 0, 1, 2])):
        override = {"driver": some(*_DRIVERS), rng.choice(["port", "timeout_s", "name", "baud"]):
                    weird_value(rng, limits)}
        section[rng.choice(_DEVICE_KEYS)] = some(override, {"port": "/dev/null"})
    if rng.random() < 0.2:
        section["extras"] = some({"force": {"driver": some(*_DRIVERS)}}, {"force": 1}, [])
    doc: dict[str, Any] = {"devices": section if rng.random() < 0.95 else weird_value(rng, limits)}
    if rng.random() < 0.3:
        doc.update(_sparse(rng, default_config_dict()))
    return toml_dumps(doc).encode("utf-8", "surrogatepass")


CONFIG_FAMILIES: dict[str, tuple[float, Callable[[random.Random, ConfigLimits], bytes]]] = {
    "devices": (0.06, _fam_devices),
    "wrong_values": (0.19, _fam_wrong_values),
    "structure": (0.12, _fam_structure),
    "numbers": (0.12, _fam_numbers),
    "strings": (0.06, _fam_strings),
    "deep": (0.05, _fam_deep),
    "broken_syntax": (0.08, _fam_broken),
    "binary": (0.07, _fam_binary),
    "mutated_valid": (0.20, _fam_mutated),
    "valid": (0.05, _fam_valid),
}
PATH_CASES = ("missing", "directory", "long_name")


def _pick_family(rng: random.Random, families: dict[str, tuple[float, Any]]) -> str:
    names = list(families)
    return rng.choices(names, weights=[families[n][0] for n in names])[0]


@dataclass
class Case:
    """One generated input: `data` written to a file, or a special path (`path_kind`)."""

    kind: str  # "config" | "run" | "replay"
    index: int
    family: str
    data: bytes | None
    path_kind: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def config_case(seed: int, index: int, limits: ConfigLimits = ConfigLimits()) -> Case:
    rng = random.Random(f"config:{seed}:{index}")
    if rng.random() < 0.01:
        return Case("config", index, "path", None, rng.choice(PATH_CASES))
    family = _pick_family(rng, CONFIG_FAMILIES)
    return Case("config", index, family, CONFIG_FAMILIES[family][1](rng, limits))


def _fault_spec(rng: random.Random) -> Any:
    from devices.sim.faults import KNOWN_FAULTS

    name = rng.choice([*KNOWN_FAULTS, "nonsense", "", "Stain", "ltmi_dropout", "stain stain"])
    spec = name
    if rng.random() < 0.5:
        spec += "@" + rng.choice(["0", "0.5", "-1", "nan", "inf", "1e400", "x", "", "1e-300", "3"])
    if rng.random() < 0.4:
        spec += ":" + rng.choice(["c1", "c4", "w4", "ltmi", "uv", "", "W4", "vacuum"])
    return spec if rng.random() < 0.9 else rng.choice([1, 1.5, True, [], {}])


def _calibration_text(rng: random.Random) -> bytes:
    data = json.loads((ROOT / "cell" / "data" / "calibration_default.json").read_text())
    leaves = list(_leaves(data))
    for _ in range(rng.choice([1, 2])):
        op = rng.randrange(5)
        path, value = rng.choice(leaves)
        if op == 0:
            _del(data, path)
            leaves = list(_leaves(data))
        elif op == 1:
            _set(data, path, rng.choice([None, "x", [], {}, True, -1, 0, 1e308, [[1, 2]], [1, 2, 3, 4]]))
        elif op == 2 and isinstance(value, (int, float)):
            _set(data, path, rng.choice([value * 1e9, -value, 0.0, value + 1]))
        elif op == 3:
            data[rng.choice(["extra", "version", "format"])] = rng.choice([2, "x", None, 0])
        else:
            text = json.dumps(data).encode()
            return _mutate_bytes(rng, text, rng.randint(1, 4))
    text = json.dumps(data, allow_nan=True)
    if rng.random() < 0.2:
        text = text.replace("0.", "NaN", 1) if rng.random() < 0.5 else text.replace("1", "Infinity", 1)
    return text.encode()


def run_case(seed: int, index: int) -> Case:
    """A config for `cell run` that keeps the run short: [run] and a few process/control values fuzzed."""
    rng = random.Random(f"run:{seed}:{index}")
    limits = ConfigLimits(max_depth=20, max_digits=500)
    run: dict[str, Any] = {"max_sim_time_s": 1.0}
    extra: dict[str, Any] = {}
    doc: dict[str, Any] = {"run": run}
    op = rng.randrange(5)
    if op <= 1:
        run["faults"] = [_fault_spec(rng) for _ in range(rng.choice([1, 1, 2, 3]))]
        family = "run_faults"
    elif op == 2:
        family = "run_calibration"
        extra["calibration"] = base64.b64encode(_calibration_text(rng)).decode()
        run["calibration_file"] = "@calibration"  # replaced by the file's path
        if rng.random() < 0.2:
            run["calibration_file"] = rng.choice(["", "/nonexistent/c.json", ".", "/dev/null"])
            extra.pop("calibration")
    elif op == 3:
        family = "run_params"
        key = rng.choice(["tick_s", "preview_every_n_frames", "max_sim_time_s"])
        run[key] = rng.choice([1.0, 0.5, 1e-3, 1, 2, 10**6, weird_number(rng, limits)]) if key != "max_sim_time_s" \
            else rng.choice([0.05, 0.1, 1e-9, 0.3])
    elif op == 4 and rng.random() < 0.4:
        family = "run_sim"
        if rng.random() < 0.5:
            camera = rng.choice(["c1", "c2", "c3"])
            doc["sim"] = {camera: {"shape": rng.choice([[16, 16], [16, 17], [10**30, 20], [100_000, 100_000],
                                                        [2**31, 2], [64, 64]])}}
        else:
            data = default_config_dict()["sim"]
            path, value = rng.choice(list(_leaves(data)))
            doc["sim"] = {}
            _set(doc["sim"], path, weird_number(rng, limits, value) if isinstance(value, (int, float))
                 else weird_value(rng, limits, value))
    else:
        family = "run_process"
        data = default_config_dict()
        section = rng.choice(["process", "control"])
        leaves = list(_leaves({section: data[section]}))
        path, value = rng.choice(leaves)
        new = rng.choice([value, weird_number(rng, limits, value), value * 2 if isinstance(value, float) else value])
        node = doc
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = new
    return Case("run", index, family, toml_dumps(doc).encode(), extra=extra)


# ------------------------------------------------------------------------------------------------
# hypothesis strategies of TOML documents (tests/cell/test_fuzz_config.py draws from them too)
# ------------------------------------------------------------------------------------------------


def toml_documents(limits: ConfigLimits = ConfigLimits(max_depth=30, max_digits=300), *,
                   printable_keys: bool = False) -> Any:
    """A hypothesis strategy of TOML texts: the config's own keys and others, values of every type.

    `printable_keys` keeps control characters out of the keys invented (they reach the error message).
    """
    from hypothesis import strategies as st

    key_text = st.text(alphabet=st.characters(exclude_categories=("Cc", "Cs")) if printable_keys
                       else st.characters(exclude_categories=("Cs",)), min_size=1, max_size=8)

    defaults = default_config_dict()
    leaf_paths = [path for path, _ in _leaves(defaults)]
    section_names = sorted({p[0] for p in leaf_paths})
    scalars = st.one_of(
        st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=30), st.sampled_from(_WEIRD_STRINGS + _UNICODE),
        st.integers(min_value=1, max_value=limits.max_digits).map(lambda n: Raw("9" * n)),
        st.sampled_from([Raw("1e400"), Raw("-nan"), Raw("1979-05-27"), Raw("07:32:00"), Raw("0xff")]),
        st.integers(min_value=1, max_value=limits.max_depth).map(lambda d: Raw("[" * d + "]" * d)),
    )
    values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                           st.dictionaries(key_text, inner, max_size=3)),
                          max_leaves=8)

    @st.composite
    def document(draw: Any) -> str:
        doc = copy.deepcopy(defaults) if draw(st.booleans()) else {}
        for path in draw(st.lists(st.sampled_from(leaf_paths), max_size=6)):
            node = doc
            for part in path[:-1]:
                child = node.setdefault(part, {})
                if not isinstance(child, dict):
                    break
                node = child
            else:
                node[path[-1]] = draw(values)
        for _ in range(draw(st.integers(0, 2))):
            section = draw(st.sampled_from([*section_names, "extra"]))
            target = doc.setdefault(section, {})
            if isinstance(target, dict):
                target[draw(key_text)] = draw(values)
        text = toml_dumps(doc)
        if draw(st.integers(0, 9)) == 0:  # now and then a broken character
            position = draw(st.integers(0, len(text)))
            text = text[:position] + draw(st.sampled_from(list("[]{}=\"'\n#\\\x00"))) + text[position:]
        return text

    return document()


# ================================================================================================
# Replay cases
# ================================================================================================


@dataclass
class Corpus:
    """The logs mutated: a real run's log (if given) and synthetic runs, with their record offsets."""

    logs: dict[str, bytes]
    records: dict[str, list[int]]
    decoded: dict[str, Any]


def _record_offsets(data: bytes) -> list[int]:
    offsets, position = [], 8
    while position + 9 <= len(data):
        offsets.append(position)
        length = int.from_bytes(data[position + 1 : position + 9], "little")
        position += 9 + length
    return offsets


def build_corpus(base: Path | None) -> Corpus:
    from logs.reader import read_log
    from logs.testing import write_synthetic_run

    logs: dict[str, bytes] = {}
    for name, kwargs in (("synthetic", {}), ("synthetic_failed", {"final_failure": True}),
                         ("synthetic_crashed", {"crash_after_stage": "coarse"}),
                         ("synthetic_small", {"ticks_per_stage": 4})):
        buf = io.BytesIO()
        write_synthetic_run(buf, **kwargs)  # type: ignore[arg-type]
        logs[name] = buf.getvalue()
    if base is not None:
        logs["real"] = base.read_bytes()
    decoded = {name: read_log(data) for name, data in logs.items() if name in ("synthetic", "synthetic_small")}
    if "real" in logs:
        decoded["real"] = read_log(logs["real"], topics=None)
    # the same synthetic run, uncompressed and without CRCs: flipped bytes reach the JSON decoder
    logs["synthetic_plain"] = rewrite_log(decoded["synthetic_small"], compressed=False)
    return Corpus(logs, {name: _record_offsets(data) for name, data in logs.items()}, decoded)


def rewrite_log(contents: Any, *, compressed: bool = True, messages: list[tuple[str, int, bytes]] | None = None,
                metadata: dict[str, dict[str, str]] | None = None, drop_topics: tuple[str, ...] = ()) -> bytes:
    """A valid MCAP holding `messages` (topic, log time, raw payload bytes), by default those of `contents`."""
    from mcap.writer import CompressionType, Writer

    if messages is None:
        messages = [(m.topic, m.log_time_ns, json.dumps(m.payload).encode()) for m in contents.messages]
    buf = io.BytesIO()
    writer = Writer(buf, compression=CompressionType.ZSTD if compressed else CompressionType.NONE,
                    enable_crcs=compressed, chunk_size=64 * 1024)
    writer.start(profile=contents.profile or "", library="fuzz")
    channels: dict[str, int] = {}
    for topic, log_time, data in messages:
        if drop_topics and topic.startswith(drop_topics):
            continue
        if topic not in channels:
            name, schema = contents.schemas.get(topic, ("unknown", {}))
            schema_id = writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            channels[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
        writer.add_message(channels[topic], log_time, data, log_time)
    for name, values in (contents.metadata if metadata is None else metadata).items():
        writer.add_metadata(name, values)
    for attachment in contents.attachments:
        writer.add_attachment(attachment.log_time_ns, attachment.log_time_ns, attachment.name,
                              attachment.media_type, attachment.data)
    writer.finish()
    return buf.getvalue()


_WEIRD_JSON: list[Any] = [None, "", "x", "FAILURE", -1, 0, 1.5, 10**30, -(10**30), 1e308, True, [], {}, [1, 2],
                          {"id": 1}, [None], ["a", 1], "1", 2**64, "\u0000", "😀" * 3]
_RAW_JSON = [b"", b"{", b"[]", b"1", b"null", b'"s"', b"NaN", b'{"tick": NaN}', b'{"tick": Infinity}',
             b'{"tick": 1e999}', b'{"tick": -1e999}', b"\xff\xfe", b'{"a": "\\ud800"}']


def _raw_json(rng: random.Random) -> bytes:
    roll = rng.randrange(4)
    if roll == 0:
        depth = rng.choice([100, 1000, 10_000, 100_000])
        return b'{"a": ' + b"[" * depth + b"]" * depth + b"}"
    if roll == 1:
        return b'{"tick": ' + b"9" * rng.choice([300, 4300, 4301, 10_000]) + b"}"
    if roll == 2:
        return rng.randbytes(rng.randint(1, 64))
    return rng.choice(_RAW_JSON)


def _mutate_payload(rng: random.Random, payload: Any) -> Any:
    """One structural change to a decoded payload (keys dropped, values of the wrong type, lists broken)."""
    if not isinstance(payload, dict) or not payload:
        return rng.choice(_WEIRD_JSON)
    payload = copy.deepcopy(payload)
    containers: list[Any] = [payload]
    for value in payload.values():
        if isinstance(value, list):
            containers.append(value)
            containers.extend(v for v in value[:20] if isinstance(v, dict))
        elif isinstance(value, dict):
            containers.append(value)
    target = rng.choice(containers)
    if isinstance(target, list):
        if target and rng.random() < 0.5:
            target[rng.randrange(len(target))] = rng.choice(_WEIRD_JSON)
        else:
            target.append(rng.choice(_WEIRD_JSON))
        return payload
    if not target:
        target["x"] = 1
        return payload
    key = rng.choice(list(target))
    op = rng.randrange(3)
    if op == 0:
        del target[key]
    elif op == 1:
        target[key] = rng.choice(_WEIRD_JSON)
    else:
        target[key] = rng.choice([math.nan, math.inf, -math.inf]) if rng.random() < 0.3 else [target[key]]
    return payload


_ANALYSED_TOPICS = ["/tree/tick", "/run/summary", "/failure", "/stage", "/tree/structure", "/blackboard",
                    "/sim/truth", "/cell/state", "/controller"]


def _fam_payloads(rng: random.Random, corpus: Corpus) -> tuple[str, bytes]:
    """Valid MCAP, damaged content: payloads mutated, dropped, duplicated, reordered, metadata changed."""
    source = "real" if "real" in corpus.decoded and rng.random() < 0.3 else rng.choice(["synthetic",
                                                                                      "synthetic_small"])
    contents = corpus.decoded[source]
    messages = [(m.topic, m.log_time_ns, m.payload) for m in contents.messages
                if not m.topic.startswith("/camera")]
    out: list[tuple[str, int, Any]] = list(messages)
    metadata = copy.deepcopy(contents.metadata)
    for _ in range(rng.choice([1, 1, 2, 3, 5])):
        op = rng.randrange(10)
        topic = rng.choice(_ANALYSED_TOPICS)
        idx = [i for i, m in enumerate(out) if m[0] == topic] or list(range(len(out)))
        i = rng.choice(idx)
        t, log_time, payload = out[i]
        if op <= 3:
            out[i] = (t, log_time, _mutate_payload(rng, payload))
        elif op == 4:  # the same change to every message of a topic
            key = rng.choice(list(payload)) if isinstance(payload, dict) and payload else "tick"
            value = rng.choice(_WEIRD_JSON + ["__drop__"])
            for j in idx:
                p = out[j][2]
                if isinstance(p, dict):
                    p = dict(p)
                    if value == "__drop__":
                        p.pop(key, None)
                    else:
                        p[key] = value
                    out[j] = (out[j][0], out[j][1], p)
        elif op == 5:
            out[i] = (t, log_time, Raw(_raw_json(rng).decode("latin-1")))
        elif op == 6:
            del out[i]
        elif op == 7:
            out.insert(rng.randrange(len(out) + 1), out[i])
        elif op == 8:
            rng.shuffle(out) if rng.random() < 0.2 else out.reverse()
        else:
            name = rng.choice(list(metadata) or ["microcell"])
            metadata.setdefault(name, {})[rng.choice(["seed", "version", "config"])] = rng.choice(
                ["", "x", "-1", "1e9", "9" * 5000, "nan", "{"])
    encoded = [(t, lt, p.encode("latin-1") if isinstance(p, Raw) else json.dumps(p).encode()) for t, lt, p in out]
    return f"payloads:{source}", rewrite_log(contents, compressed=rng.random() < 0.5, messages=encoded,
                                             metadata=metadata)


def _mutate_log_bytes(rng: random.Random, data: bytes, offsets: list[int]) -> tuple[str, bytes]:
    buf = bytearray(data)
    op = rng.choice(["truncate", "flip", "flip", "zero", "duplicate", "delete", "insert", "record", "record",
                     "tail"])
    n = len(buf)
    if op == "truncate":
        return op, bytes(buf[: rng.randrange(n)])
    if op == "tail":  # damage near the footer and summary, where the index lives
        start = max(0, n - rng.randint(1, 4096))
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(start, n)
            buf[i] ^= rng.randint(1, 255)
        return op, bytes(buf)
    if op == "flip":
        for _ in range(rng.choice([1, 1, 2, 5, 20, 100])):
            i = rng.randrange(n)
            buf[i] ^= rng.randint(1, 255)
        return op, bytes(buf)
    i = rng.randrange(n)
    length = rng.choice([1, 8, 9, 64, 512, 4096, 65536])
    if op == "zero":
        buf[i : i + length] = bytes(len(buf[i : i + length]))
    elif op == "duplicate":
        buf[i:i] = buf[i : i + length]
    elif op == "delete":
        del buf[i : i + length]
    elif op == "insert":
        buf[i:i] = rng.randbytes(length)
    else:  # a record's opcode or length field, or the start of its body
        inside = [o for o in offsets if o + 9 <= len(buf)]  # an earlier damage may have moved the end
        at = rng.choice(inside) if inside else 8
        if at + 9 > len(buf):
            return "record:none", bytes(buf)
        field_op = rng.randrange(4)
        if field_op == 0:
            buf[at] = rng.randrange(256)
        elif field_op == 1:
            length_now = int.from_bytes(buf[at + 1 : at + 9], "little")
            new = rng.choice([0, 1, length_now - 1, length_now + 1, length_now * 2, 2**32, 2**63, 2**64 - 1,
                              rng.randrange(2**64)])
            buf[at + 1 : at + 9] = (new % 2**64).to_bytes(8, "little")
        elif field_op == 2:
            k = at + 9 + rng.randrange(32)
            if k < len(buf):
                buf[k] ^= rng.randint(1, 255)
        else:  # a length field inside the body (string/bytes prefixes are 4 bytes, counts 8)
            k = at + 9 + rng.randrange(0, 24)
            width = rng.choice([4, 8])
            if k + width <= len(buf):
                buf[k : k + width] = rng.choice([b"\xff" * width, b"\x00" * width, rng.randbytes(width)])
        op = f"record:{field_op}"
    return op, bytes(buf)


def _foreign(rng: random.Random) -> tuple[str, bytes]:
    choices: list[tuple[str, Callable[[], bytes]]] = [
        ("text", lambda: b"this is not a log\n" * rng.randint(1, 100)),
        ("png", _png_bytes),
        ("zip", lambda: _zip_bytes("run.mcap", b"\x89MCAP0\r\n")),
        ("gzip", lambda: gzip.compress(b"\x89MCAP0\r\n" + rng.randbytes(100))),
        ("json", lambda: json.dumps({"outcome": "success"}).encode()),
        ("toml", lambda: (ROOT / "docs" / "strict-fallback.toml").read_bytes()),
        ("random", lambda: rng.randbytes(rng.choice([1, 7, 8, 9, 100, 10_000]))),
        ("magic_prefix", lambda: b"\x89MCAP0\r\n"[: rng.randint(1, 8)]),
        ("magic_garbage", lambda: b"\x89MCAP0\r\n" + rng.randbytes(rng.choice([0, 1, 9, 100, 5000]))),
        ("magic_twice", lambda: b"\x89MCAP0\r\n" * 2),
        ("elf", lambda: b"\x7fELF" + rng.randbytes(60)),
        ("utf16", lambda: "\ufeff\x89MCAP".encode("utf-16")),
    ]
    name, make = rng.choice(choices)
    return f"foreign:{name}", make()


def _foreign_mcap(rng: random.Random) -> bytes:
    """A valid MCAP from another program: other topics, other encodings, no microcell metadata."""
    from mcap.writer import CompressionType, Writer

    buf = io.BytesIO()
    writer = Writer(buf, compression=rng.choice([CompressionType.ZSTD, CompressionType.NONE]))
    writer.start(profile=rng.choice(["", "ros2", "microcell"]), library="other")
    schema = writer.register_schema(name="pkg/Msg", encoding=rng.choice(["ros2msg", "protobuf", "jsonschema"]),
                                    data=rng.randbytes(20))
    for topic in rng.sample(["/tree/tick", "/run/summary", "/imu", "/failure", "/stage", "/tree/structure"], 3):
        channel = writer.register_channel(topic=topic, message_encoding=rng.choice(["cdr", "json", "protobuf"]),
                                          schema_id=schema)
        for i in range(rng.randint(0, 20)):
            data = rng.randbytes(16) if rng.random() < 0.5 else json.dumps({"tick": i, "x": [i]}).encode()
            writer.add_message(channel, i * 1000, data, i * 1000)
    writer.finish()
    return buf.getvalue()


REPLAY_FAMILIES: dict[str, float] = {
    "bytes:real": 0.25,  # byte-level damage of the real log (large: the slow cases)
    "bytes:synthetic": 0.30,
    "bytes:plain": 0.10,  # uncompressed, CRC-less: damage reaches records and JSON
    "multi": 0.06,  # 2-4 damages stacked
    "splice": 0.03,
    "payloads": 0.20,
    "foreign": 0.04,
    "foreign_mcap": 0.015,
    "special": 0.005,  # empty file, missing path, a directory
}


def replay_case(seed: int, index: int, corpus: Corpus, families: dict[str, float] = REPLAY_FAMILIES) -> Case:
    rng = random.Random(f"replay:{seed}:{index}")
    if "real" not in corpus.logs:
        families = {k: v for k, v in families.items() if k != "bytes:real"}
    family = _pick_family(rng, {k: (v, None) for k, v in families.items()})
    synthetic = ["synthetic", "synthetic_failed", "synthetic_crashed", "synthetic_small"]
    if family.startswith("bytes:") or family == "multi":
        source = {"bytes:real": "real", "bytes:plain": "synthetic_plain"}.get(family) or rng.choice(
            synthetic + (["real"] if family == "multi" and "real" in corpus.logs else []))
        data = corpus.logs[source]
        ops = []
        for _ in range(rng.randint(2, 4) if family == "multi" else 1):
            op, data = _mutate_log_bytes(rng, data, corpus.records[source])
            ops.append(op)
            if not data:
                break
        return Case("replay", index, f"{family.split(':')[0]}-{source}:{'+'.join(ops)}", data,
                    extra={"source": source})
    if family == "splice":
        a, b = rng.sample(synthetic, 2)
        da, db = corpus.logs[a], corpus.logs[b]
        return Case("replay", index, "splice", da[: rng.randrange(len(da))] + db[rng.randrange(len(db)):])
    if family == "payloads":
        name, data = _fam_payloads(rng, corpus)
        return Case("replay", index, name, data)
    if family == "foreign":
        name, data = _foreign(rng)
        return Case("replay", index, name, data)
    if family == "foreign_mcap":
        return Case("replay", index, "foreign_mcap", _foreign_mcap(rng))
    kind = rng.choice(["empty", "missing", "directory"])
    return Case("replay", index, f"special:{kind}", b"" if kind == "empty" else None, None if kind == "empty" else kind)


# ================================================================================================
# Running one case and judging it
# ================================================================================================


class _CurrentStderr(logging.StreamHandler):  # type: ignore[type-arg]
    """A log handler writing to whatever sys.stderr is now (so each case's captured stderr gets it)."""

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass



@dataclass
class CliResult:
    code: int | None
    stdout: str
    stderr: str
    exception: str | None  # the traceback of an exception out of main()
    exc: BaseException | None = None


def run_cli(argv: list[str]) -> CliResult:
    """`cell.cli.main(argv)` in this process, stdout and stderr captured, SystemExit caught."""
    from cell.cli import main

    # main() calls logging.basicConfig, which does nothing once the root logger has a handler: this one,
    # for the call only, sends log records to the captured stderr as the CLI's own handler would.
    root = logging.getLogger()
    handler = _CurrentStderr()
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    out, err = io.StringIO(), io.StringIO()
    code: int | None = None
    exception = None
    exc: BaseException | None = None
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exit_:
                code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 2)
            except BaseException as error:  # noqa: BLE001 - the bug this looks for (KeyboardInterrupt too)
                exception = traceback.format_exc()
                exc = error
    finally:
        root.removeHandler(handler)
    return CliResult(code, out.getvalue(), err.getvalue(), exception, exc)


def signature_of(exc: BaseException) -> str:
    """Exception type, the innermost frame in the project and the innermost frame overall."""
    frames = traceback.extract_tb(exc.__traceback__)
    own = [f for f in frames if any(f"{os.sep}{d}{os.sep}" in f.filename for d in PROJECT_DIRS)
           and "benchmarks" not in f.filename and "tests" not in f.filename]

    def where(f: traceback.FrameSummary) -> str:
        path = Path(f.filename)
        with contextlib.suppress(ValueError):
            return f"{path.relative_to(ROOT)}:{f.lineno}"
        return f"{'/'.join(path.parts[-2:])}:{f.lineno}"

    parts = [type(exc).__name__]
    if own:
        parts.append(f"{where(own[-1])} ({own[-1].name})")
    if frames and not own:
        parts.append(f"{where(frames[-1])} ({frames[-1].name})")
    return " ".join(parts)


def _tail(text: str, lines: int = 8) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


@dataclass
class Verdict:
    kind: str = "ok"  # ok | error | bug
    problems: list[tuple[str, str]] = field(default_factory=list)  # (signature, detail)
    warnings: list[str] = field(default_factory=list)
    parts: dict[str, float] = field(default_factory=dict)  # seconds of the direct call and of the CLI

    def bug(self, signature: str, detail: str) -> None:
        self.kind = "bug"
        self.problems.append((signature, detail))


def _check_message(verdict: Verdict, what: str, result: CliResult, path: str) -> None:
    """Exit 2 prints one line, "cell: error: ...", naming the file."""
    lines = result.stderr.rstrip("\n").split("\n")
    if not any(line.startswith("cell: error:") for line in lines):
        verdict.bug(f"{what}: exit 2 without a 'cell: error:' line", _tail(result.stderr))
    elif len(lines) > 1 or "\r" in result.stderr or "\x1b" in result.stderr:
        verdict.bug(f"{what}: the error message is not one line (control characters of the input printed raw)",
                    result.stderr[:400])
    elif path not in result.stderr:
        verdict.bug(f"{what}: the error message does not name the file", _tail(result.stderr))
    elif len(result.stderr) > MAX_MESSAGE_CHARS:
        verdict.bug(f"{what}: an error message of over {MAX_MESSAGE_CHARS} characters (it echoes the input)",
                    f"{len(result.stderr)} characters: {result.stderr[:200]}...")


def _check_cli(verdict: Verdict, what: str, result: CliResult, allowed: tuple[int, ...]) -> None:
    if result.exception is not None and result.exc is not None:
        verdict.bug(signature_of(result.exc), _tail(result.exception))
    elif "Traceback" in result.stderr:
        verdict.bug(f"{what}: a traceback on stderr", _tail(result.stderr))
    elif result.code not in allowed:
        verdict.bug(f"{what}: exit code {result.code}", _tail(result.stderr))


def check_config_file(path: Path) -> Verdict:
    """load_config then `cell tree --config path`: a CellConfig or ConfigError, exit 0 or 2, no traceback."""
    from cell.config import CellConfig, ConfigError, load_config

    verdict = Verdict()
    loaded: bool | None = None
    started = time.perf_counter()
    try:
        config = load_config(path)
        loaded = isinstance(config, CellConfig)
        if not loaded:
            verdict.bug("load_config returned no CellConfig", repr(type(config)))
    except ConfigError as error:
        loaded = False
        if str(path) not in str(error):
            verdict.bug("ConfigError does not name the file", str(error)[:300])
    except Exception as error:
        verdict.bug(signature_of(error), _tail(traceback.format_exc()))
    verdict.parts["direct"] = time.perf_counter() - started
    started = time.perf_counter()
    result = run_cli(["tree", "--config", str(path)])
    verdict.parts["cli"] = time.perf_counter() - started
    _check_cli(verdict, "cell tree", result, (0, 2))
    if result.exception is None and result.code in (0, 2):
        if loaded is not None and result.code != (0 if loaded else 2):
            verdict.bug(f"cell tree: exit {result.code} although load_config {'accepted' if loaded else 'refused'}"
                        " the file", _tail(result.stderr))
        if result.code == 2:
            _check_message(verdict, "cell tree", result, str(path))
    if verdict.kind != "bug":
        verdict.kind = "ok" if loaded else "error"
    return verdict


def check_run_config(path: Path, out: Path) -> Verdict:
    """`cell run --config path --out out`: exit 0/1/2, no traceback, no log after 2, a whole log after 0/1."""
    from logs.reader import LogError, read_log

    verdict = Verdict()
    if out.exists():
        out.unlink()
    result = run_cli(["run", "--config", str(path), "--seed", "1", "--out", str(out), "--json"])
    _check_cli(verdict, "cell run", result, (0, 1, 2))
    if result.code == 2 and verdict.kind != "bug":
        verdict.kind = "error"
        _check_message(verdict, "cell run", result, "")
        for left in (out, out.with_name(f"{out.stem}.partial{out.suffix}")):
            if left.exists():
                verdict.bug("cell run: exit 2 left a log behind", f"{left} ({left.stat().st_size} bytes)")
    elif result.code in (0, 1) and verdict.kind != "bug":
        try:
            contents = read_log(out)
            if contents.truncated or contents.last("/run/summary") is None:
                verdict.bug("cell run: exit 0/1 with an unfinished log", "; ".join(contents.problems)[:300])
        except LogError as error:
            verdict.bug("cell run: exit 0/1 with no readable log", str(error))
    elif result.exception is not None and out.exists():
        with contextlib.suppress(LogError):
            if read_log(out).truncated:
                verdict.problems.append(("(after the traceback) a half-written log", str(out)))
    return verdict


def _strict_json(text: str) -> Any:
    def refuse(name: str) -> Any:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def check_replay_file(path: Path, variant: int) -> Verdict:
    """read_log + analyse + format_summary + state_at_tick, then `cell replay path ...` in-process."""
    from logs.reader import LogError, read_log
    from logs.replay import analyse, format_summary, state_at_tick

    verdict = Verdict()
    readable: bool | None = None
    last_tick, last_time = None, None
    started = time.perf_counter()
    try:
        contents = read_log(path)
        analysis = analyse(contents)
        format_summary(analysis)
        json.dumps(analysis, default=str)
        last_tick = analysis.get("last_tick")
        last_time = analysis.get("sim_time_s")
        state_at_tick(contents, last_tick if isinstance(last_tick, int) else 0)
        readable = True
    except LogError as error:
        readable = False
        if str(path) not in str(error):
            verdict.bug("LogError does not name the file", str(error)[:300])
    except Exception as error:
        verdict.bug(signature_of(error), _tail(traceback.format_exc()))
    options = [["--json"], [], ["--json", "--at-tick", str(last_tick if isinstance(last_tick, int) else 1)],
               ["--json", "--at-time", str(last_time if isinstance(last_time, (int, float)) else 0.0)]]
    verdict.parts["direct"] = time.perf_counter() - started
    started = time.perf_counter()
    result = run_cli(["replay", str(path), *options[variant % len(options)]])
    verdict.parts["cli"] = time.perf_counter() - started
    _check_cli(verdict, "cell replay", result, (0, 2))
    if result.exception is None and result.code in (0, 2):
        if readable is not None and result.code != (0 if readable else 2):
            verdict.bug(f"cell replay: exit {result.code} although read_log "
                        f"{'read' if readable else 'refused'} the file", _tail(result.stderr))
        if result.code == 2:
            _check_message(verdict, "cell replay", result, str(path))
        elif "--json" in options[variant % len(options)]:
            try:
                _strict_json(result.stdout)
            except ValueError as error:
                verdict.bug("cell replay --json: the output is not JSON", str(error)[:200])
    if verdict.kind != "bug":
        verdict.kind = "ok" if readable else "error"
    return verdict


def materialise(case: Case, folder: Path) -> Path:
    """The case's input as a path in `folder`."""
    if case.path_kind == "missing":
        return folder / "does-not-exist" / ("x.toml" if case.kind != "replay" else "x.mcap")
    if case.path_kind == "directory":
        target = folder / "a-directory"
        target.mkdir(exist_ok=True)
        return target
    if case.path_kind == "long_name":
        return folder / ("n" * 300 + ".toml")
    path = folder / ("case.mcap" if case.kind == "replay" else "case.toml")
    assert case.data is not None
    path.write_bytes(case.data)
    return path


def _check(case: Case, path: Path, folder: Path) -> Verdict:
    if case.kind == "config":
        return check_config_file(path)
    if case.kind == "run":
        if "calibration" in case.extra:
            calibration = folder / "calibration.json"
            calibration.write_bytes(base64.b64decode(case.extra["calibration"]))
            path.write_bytes(path.read_bytes().replace(b"@calibration", str(calibration).encode()))
        return check_run_config(path, folder / "run.mcap")
    return check_replay_file(path, case.index)


def execute(case: Case, folder: Path) -> tuple[Verdict, float]:
    """Run one case, timed; warnings are recorded (not raised) and reported with the verdict.

    A call (the direct one or the CLI) over SLOW_S is a hang if it is that slow again when repeated: one
    slow call alone is the machine's load (other processes), not the input.
    """
    path = materialise(case, folder)
    started = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        verdict = _check(case, path, folder)
    seconds = time.perf_counter() - started
    verdict.warnings = sorted({f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})"
                               for w in caught})
    slowest = max(verdict.parts.values(), default=seconds)
    if slowest > SLOW_S and case.kind != "run":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            again = _check(case, materialise(case, folder), folder)
        verdict.parts = {k: min(v, again.parts.get(k, v)) for k, v in verdict.parts.items()}
        seconds = min(seconds, sum(again.parts.values()) or seconds)
        slowest = max(verdict.parts.values(), default=seconds)
        if slowest > SLOW_S:
            verdict.bug(f"hang: a call over {SLOW_S:.0f} s ({case.kind}, {case.family.split(':')[0]})",
                        f"{slowest:.2f} s ({verdict.parts})")
    return verdict, seconds


# ================================================================================================
# Workers and the pool
# ================================================================================================


def warm_up(kind: str, folder: Path, corpus: Corpus | None) -> None:
    """One valid case first, so that no case is timed with the imports of the code it reaches."""
    if kind == "replay":
        assert corpus is not None
        for variant in range(4):
            execute(Case("replay", variant, "warm-up", corpus.logs["synthetic_small"]), folder)
    else:
        execute(Case("config", 0, "warm-up", b"[run]\ntick_s = 0.1\n"), folder)


def _make_case(kind: str, seed: int, index: int, corpus: Corpus | None) -> Case:
    if kind == "config":
        return config_case(seed, index)
    if kind == "run":
        return run_case(seed, index)
    assert corpus is not None
    return replay_case(seed, index, corpus)


def _worker(conn: Connection, kind: str, seed: int, base: str | None, repro_dir: str) -> None:
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
    corpus = build_corpus(Path(base) if base else None) if kind == "replay" else None
    folder = Path(tempfile.mkdtemp(prefix=f"fuzz-{kind}-"))
    kept: set[str] = set()
    warm_up(kind, folder, corpus)
    conn.send(("ready", None))
    try:
        while True:
            message = conn.recv()
            if message is None:
                break
            index = message
            try:
                case = _make_case(kind, seed, index, corpus)
                verdict, seconds = execute(case, folder)
            except Exception:  # the harness itself: report it, do not die
                case = Case(kind, index, "harness", None)
                verdict, seconds = Verdict(), 0.0
                verdict.bug("harness error", traceback.format_exc()[-1500:])
            repro = None
            if verdict.kind == "bug":
                fresh = [s for s, _ in verdict.problems if s not in kept]
                if fresh and case.data is not None:
                    suffix = ".mcap" if kind == "replay" else ".toml"
                    repro_path = Path(repro_dir) / f"{kind}-seed{seed}-case{index}{suffix}"
                    repro_path.write_bytes(case.data)
                    repro = str(repro_path)
                kept.update(fresh)
            conn.send(("done", {
                "index": index, "family": case.family, "kind": verdict.kind, "seconds": seconds,
                "call_s": max(verdict.parts.values(), default=seconds),
                "problems": verdict.problems, "warnings": verdict.warnings, "size": len(case.data or b""),
                "repro": repro, "source": case.extra.get("source"),
                "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            }))
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@dataclass
class _Slot:
    process: Any
    conn: Connection
    index: int | None = None
    started: float = 0.0


def run_pool(kind: str, seed: int, indices: list[int], workers: int, base: Path | None, repro_dir: Path,
             kill_s: float = KILL_S, progress: bool = True) -> list[dict[str, Any]]:
    """Every case of `indices` through `workers` processes; a case not back after kill_s is a hang."""
    ctx = multiprocessing.get_context("spawn")
    pending = list(reversed(indices))
    results: list[dict[str, Any]] = []
    slots: list[_Slot] = []

    def start() -> _Slot:
        parent, child = ctx.Pipe()
        process = ctx.Process(target=_worker, args=(child, kind, seed, str(base) if base else None,
                                                    str(repro_dir)), daemon=True)
        process.start()
        child.close()
        slot = _Slot(process, parent)
        if not parent.poll(300) or parent.recv()[0] != "ready":
            raise RuntimeError(f"a {kind} worker did not start")
        return slot

    def feed(slot: _Slot) -> None:
        if pending:
            slot.index = pending.pop()
            slot.started = time.monotonic()
            slot.conn.send(slot.index)
        else:
            slot.index = None

    slots = [start() for _ in range(max(1, min(workers, len(indices))))]
    for slot in slots:
        feed(slot)
    last_print = time.monotonic()
    total = len(indices)
    while any(s.index is not None for s in slots):
        busy = [s for s in slots if s.index is not None]
        deadline = min(s.started for s in busy) + kill_s
        ready = wait([s.conn for s in busy], timeout=max(0.0, deadline - time.monotonic()))
        for slot in busy:
            if slot.conn in ready:
                try:
                    tag, payload = slot.conn.recv()
                except EOFError:  # the worker died (a crash of the interpreter, the memory limit...)
                    payload = {"index": slot.index, "family": "?", "kind": "bug", "seconds": time.monotonic()
                               - slot.started, "problems": [(f"worker died (exit {slot.process.exitcode})", "")],
                               "warnings": [], "size": 0, "repro": None}
                    slot.process.join(5)
                    fresh = start()
                    slot.process, slot.conn = fresh.process, fresh.conn
                results.append(payload)
                feed(slot)
            elif time.monotonic() - slot.started > kill_s:
                results.append({"index": slot.index, "family": "?", "kind": "bug", "seconds": kill_s,
                                "problems": [(f"hang: killed after {kill_s:.0f} s", "")], "warnings": [], "size": 0,
                                "repro": None})
                slot.process.kill()
                slot.process.join(5)
                fresh = start()
                slot.process, slot.conn = fresh.process, fresh.conn
                feed(slot)
        if progress and time.monotonic() - last_print > 15:
            last_print = time.monotonic()
            bugs = sum(r["kind"] == "bug" for r in results)
            print(f"  {kind}: {len(results)}/{total} cases, {bugs} BUG", file=sys.stderr, flush=True)
    for slot in slots:
        with contextlib.suppress(OSError, BrokenPipeError):
            slot.conn.send(None)
        slot.process.join(10)
        if slot.process.is_alive():
            slot.process.kill()
    return sorted(results, key=lambda r: r["index"])


def run_hypothesis(count: int, seed: int) -> list[dict[str, Any]]:
    """`count` hypothesis-drawn documents (`toml_documents()`) through check_config_file, in this process."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hyp_seed

    folder = Path(tempfile.mkdtemp(prefix="fuzz-hypothesis-"))
    results: list[dict[str, Any]] = []
    warm_up("config", folder, None)

    @hyp_seed(seed)
    @settings(max_examples=count, database=None, deadline=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(toml_documents())
    def one(text: str) -> None:
        case = Case("config", len(results), "hypothesis", text.encode("utf-8", "surrogatepass"))
        verdict, seconds = execute(case, folder)
        results.append({"index": case.index, "family": "hypothesis", "kind": verdict.kind, "seconds": seconds,
                        "call_s": max(verdict.parts.values(), default=seconds),
                        "problems": verdict.problems, "warnings": verdict.warnings, "size": len(case.data or b""),
                        "repro": text if verdict.kind == "bug" and len(text) < 400 else None})

    try:
        one()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return results


# ================================================================================================
# Summaries
# ================================================================================================


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return 0.0
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(math.ceil(q * len(ordered))) - 1)]


def _brief(detail: str) -> str:
    """The end of a traceback (the failing line and the exception), short enough for the results file."""
    lines = [line for line in detail.strip().splitlines() if line.strip() and set(line.strip()) - set("^~ ")]
    return "\n".join(lines[-3:])[-400:]


def summarise(name: str, results: list[dict[str, Any]], wall_s: float) -> dict[str, Any]:
    kinds = Counter(r["kind"] for r in results)
    times = [r["seconds"] for r in results]
    calls = [r.get("call_s", r["seconds"]) for r in results]
    families: dict[str, dict[str, Any]] = {}
    for r in results:
        family = families.setdefault(r["family"].split(":")[0], {"ok": 0, "error": 0, "bug": 0, "max_s": 0.0})
        family[r["kind"]] += 1
        family["max_s"] = round(max(family["max_s"], r["seconds"]), 3)
    bugs: dict[str, dict[str, Any]] = {}
    for r in results:
        for signature, detail in dict(r["problems"]).items():  # a signature counts once per case
            entry = bugs.setdefault(signature, {"signature": signature, "cases": 0, "families": Counter(),
                                                "first_case": r["index"], "detail": detail, "repro": None,
                                                "repro_size": None})
            entry["cases"] += 1
            entry["families"][r["family"]] += 1
            if r.get("repro") and (entry["repro_size"] is None or r["size"] < entry["repro_size"]):
                entry["repro"], entry["repro_size"], entry["first_case"] = r["repro"], r["size"], r["index"]
    warning_counts = Counter(w for r in results for w in r.get("warnings", []))
    slowest = max(results, key=lambda r: r["seconds"]) if results else None
    return {
        "name": name,
        "cases": len(results),
        "ok": kinds.get("ok", 0),
        "clean_error": kinds.get("error", 0),
        "bug": kinds.get("bug", 0),
        "wall_s": round(wall_s, 1),
        "max_case_s": round(max(times, default=0.0), 3),
        "p99_case_s": round(_percentile(times, 0.99), 3),
        "median_case_s": round(_percentile(times, 0.5), 4),
        "max_call_s": round(max(calls, default=0.0), 3),
        "p99_call_s": round(_percentile(calls, 0.99), 3),
        "slowest_case": {"index": slowest["index"], "family": slowest["family"]} if slowest else None,
        "max_worker_rss_mb": round(max((r.get("maxrss_mb", 0.0) for r in results), default=0.0)),
        "by_family": dict(sorted(families.items())),
        "bugs": [
            {**entry, "families": dict(entry["families"].most_common(5)), "detail": _brief(entry["detail"])}
            for entry in sorted(bugs.values(), key=lambda e: -e["cases"])
        ],
        "warnings": dict(warning_counts.most_common(10)),
    }


def print_table(summaries: list[dict[str, Any]]) -> None:
    header = (f"{'fuzzer':<14}{'cases':>7}{'ok':>7}{'clean err':>10}{'BUG':>6}{'case max s':>11}{'p99 s':>7}"
              f"{'call max s':>11}{'p99 s':>7}{'wall s':>8}")
    print(header)
    print("-" * len(header))
    for s in summaries:
        print(f"{s['name']:<14}{s['cases']:>7}{s['ok']:>7}{s['clean_error']:>10}{s['bug']:>6}"
              f"{s['max_case_s']:>11.3f}{s['p99_case_s']:>7.3f}{s['max_call_s']:>11.3f}{s['p99_call_s']:>7.3f}"
              f"{s['wall_s']:>8.1f}")
    print("(case: the direct call and the CLI together; call: the slower of the two, flagged over "
          f"{SLOW_S:.0f} s)")
    for s in summaries:
        if s["bugs"]:
            print(f"\n{s['name']}: {len(s['bugs'])} distinct BUG signatures")
            for bug in s["bugs"]:
                where = f"  repro: {bug['repro']}" if bug["repro"] and "\n" not in str(bug["repro"]) else ""
                print(f"  [{bug['cases']:>5} cases] {bug['signature']}  (case {bug['first_case']}){where}")
        if s["warnings"]:
            print(f"{s['name']}: warnings: {s['warnings']}")


def make_base_log(path: Path) -> None:
    """The real log the replay fuzzer mutates: `cell run --seed 1` (a subprocess, as a user would)."""
    cell = Path(sys.executable).parent / "cell"
    command = [str(cell)] if cell.exists() else [sys.executable, "-m", "cell.cli"]
    subprocess.run([*command, "run", "--seed", "1", "--out", str(path), "--json"], check=True,
                   stdout=subprocess.DEVNULL, cwd=ROOT)


def _machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def _revision() -> str:
    """The commit the fuzzed code is at, "+dirty" when the project's own code differs from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *PROJECT_DIRS], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("what", choices=("config", "replay", "all"))
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--run-cases", type=int, default=60, help="configs also tried with `cell run`")
    parser.add_argument("--hypothesis", type=int, default=500, help="hypothesis-drawn configs (in-process)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--base", type=Path, help="the real log to mutate (default: made by `cell run --seed 1`)")
    parser.add_argument("--repro-dir", type=Path, default=Path(tempfile.gettempdir()) / "microcell-fuzz")
    parser.add_argument("--kill-s", type=float, default=KILL_S)
    parser.add_argument("--case", type=int, help="run only this case (of `what`) and print its verdict")
    parser.add_argument("--write", type=Path, help="with --case: write the case's input here")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    args.repro_dir.mkdir(parents=True, exist_ok=True)

    base = args.base
    if args.what in ("replay", "all") and base is None:
        base = args.repro_dir / "base-seed1.mcap"
        if not base.exists():
            print(f"making the base log {base} (cell run --seed 1) ...", file=sys.stderr, flush=True)
            make_base_log(base)

    if args.case is not None:
        kind = "config" if args.what == "all" else args.what
        corpus = build_corpus(base) if kind == "replay" else None
        case = _make_case(kind, args.seed, args.case, corpus)
        if args.write and case.data is not None:
            args.write.write_bytes(case.data)
        folder = Path(tempfile.mkdtemp(prefix="fuzz-case-"))
        warm_up(kind, folder, corpus)
        verdict, seconds = execute(case, folder)
        print(json.dumps({"family": case.family, "kind": verdict.kind, "seconds": round(seconds, 3),
                          "problems": verdict.problems, "warnings": verdict.warnings}, indent=2))
        return 0

    summaries: list[dict[str, Any]] = []
    indices = list(range(args.cases))
    if args.what in ("config", "all"):
        started = time.perf_counter()
        results = run_pool("config", args.seed, indices, args.workers, None, args.repro_dir, args.kill_s)
        summaries.append(summarise("config", results, time.perf_counter() - started))
        if args.hypothesis:
            started = time.perf_counter()
            results = run_hypothesis(args.hypothesis, args.seed)
            summaries.append(summarise("config/hypo", results, time.perf_counter() - started))
        if args.run_cases:
            started = time.perf_counter()
            results = run_pool("run", args.seed, list(range(args.run_cases)), args.workers, None, args.repro_dir,
                               args.kill_s)
            summaries.append(summarise("config/run", results, time.perf_counter() - started))
    if args.what in ("replay", "all"):
        started = time.perf_counter()
        results = run_pool("replay", args.seed, indices, args.workers, base, args.repro_dir, args.kill_s)
        summary = summarise("replay", results, time.perf_counter() - started)
        summary["base_log_bytes"] = base.stat().st_size if base else None
        summaries.append(summary)

    print_table(summaries)
    previous: dict[str, Any] = {}
    if args.out.exists() and args.what != "all":
        with contextlib.suppress(ValueError):
            previous = json.loads(args.out.read_text()).get("runs", {})
    revision = _revision()
    for summary in summaries:
        summary["revision"] = revision
    runs = {**previous, **{s["name"]: s for s in summaries}}
    record = {"machine": _machine(), "seed": args.seed, "slow_s": SLOW_S, "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2, default=str) + "\n")
    print(f"\nwritten {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
