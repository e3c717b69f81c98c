"""The "values" cases of benchmarks/safe_stop.py: extreme-but-valid config values and CLI numbers.

`levers()` walks `cell.config.CellConfig` (its nested models' `model_fields`) and returns every number,
bool, literal and tuple of numbers with its pydantic bounds (ge / gt / le / lt from the field's metadata,
or from the element annotations of a tuple). `values_case(seed, index)` draws one case from them: 1-4
keys set at or near a bound (the bound itself, the next float inside an open bound, just inside, a
log-uniform draw within; for an unbounded side 1e15 .. 1.8e308), plus CLI numbers at their extremes
(`--seed` 0 / 2**32-1 / -1 / 2**64, `--fault name@t` with t from 0 to 1.8e308, `--pause-at T:D` with D up
to inf). Nothing here imports the CLI; the generator is deterministic in (seed, index).
"""

from __future__ import annotations

import math
import random
import sys
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.fuzz import toml_value  # noqa: E402 - one TOML writer for both fuzzers

HUGE = (1e15, 1e100, 1e300, sys.float_info.max)
TINY = (5e-324, 1e-300, 1e-12, 1e-6)
MAX_TOML_INT = 2**63 - 1
FULL_SHARE = 0.03  # cases that run a whole assembly (max_sim_time_s left at the config's value)
SHORT_SIM_S = (5.0, 30.0)  # the other cases pin [run] max_sim_time_s in this range
SHORT_LIMIT_S, FULL_LIMIT_S = 10.0, 60.0  # wall-time limit of a case: over it, a HANG
SKIPPED = {"faults", "calibration_file", "preparation", "devices"}  # not numbers (faults: drawn separately)
FAULT_NAMES = ("stain", "light-change", "vibration", "ltmi-dropout", "camera-drop", "stage-timeout",
               "stage-stall", "ltmi-dead", "camera-dead", "vacuum-loss", "uv-failure", "estop")


@dataclass(frozen=True)
class Bounds:
    lo: float | None = None
    lo_open: bool = False
    hi: float | None = None
    hi_open: bool = False


@dataclass(frozen=True)
class Lever:
    """One config value that can be set: its dotted path, kind and bounds (per element for a tuple)."""

    path: tuple[str, ...]
    kind: str  # float | int | bool | literal | tuple
    bounds: Bounds = Bounds()
    choices: tuple[Any, ...] = ()
    elements: tuple[tuple[str, Bounds], ...] = ()  # a tuple's element kinds and bounds
    default: Any = None
    siblings: tuple[tuple[str, Any], ...] = ()  # required fields of the same table, with their defaults

    @property
    def key(self) -> str:
        return ".".join(self.path)


def _bounds(metadata: list[Any]) -> Bounds:
    found: dict[str, Any] = {}
    for item in metadata:
        for name in ("ge", "gt", "le", "lt"):
            value = getattr(item, name, None)
            if value is not None:
                found[name] = float(value)
        for sub in getattr(item, "metadata", ()) or ():  # a FieldInfo inside Annotated
            for name in ("ge", "gt", "le", "lt"):
                value = getattr(sub, name, None)
                if value is not None:
                    found[name] = float(value)
    lo = found.get("ge", found.get("gt"))
    hi = found.get("le", found.get("lt"))
    return Bounds(lo, "gt" in found and "ge" not in found, hi, "lt" in found and "le" not in found)


def _scalar_kind(annotation: Any) -> tuple[str | None, list[Any], tuple[Any, ...]]:
    """(kind, metadata of an Annotated, literal choices) of a scalar annotation; kind None if not one."""
    metadata: list[Any] = []
    if typing.get_origin(annotation) is typing.Annotated:
        base, *metadata = typing.get_args(annotation)
        annotation = base
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(options) != 1:
            return None, metadata, ()
        return _scalar_kind(options[0])[0], metadata, ()
    if typing.get_origin(annotation) is typing.Literal:
        return "literal", metadata, typing.get_args(annotation)
    if annotation is bool:
        return "bool", metadata, ()
    if annotation is int:
        return "int", metadata, ()
    if annotation is float:
        return "float", metadata, ()
    return None, metadata, ()


def levers() -> list[Lever]:
    """Every settable number / bool / literal / numeric tuple of the config, with its bounds."""
    from pydantic import BaseModel

    from cell.config import CellConfig

    found: list[Lever] = []

    def walk(model: type[BaseModel], instance: Any, prefix: tuple[str, ...]) -> None:
        # a table given in part needs its required fields (e.g. [control.centre] kp, ki, ...)
        required = tuple((".".join((*prefix, name)), _plain(getattr(instance, name)))
                         for name, info in model.model_fields.items() if info.is_required())
        for name, info in model.model_fields.items():
            if name in SKIPPED:
                continue
            annotation, default = info.annotation, getattr(instance, name, None)
            path = (*prefix, name)
            if isinstance(annotation, type) and issubclass(annotation, BaseModel):
                walk(annotation, default, path)
                continue
            if typing.get_origin(annotation) is tuple:
                elements: list[tuple[str, Bounds]] = []
                for arg in typing.get_args(annotation):
                    if arg is Ellipsis:
                        elements = []
                        break
                    kind, meta, _ = _scalar_kind(arg)
                    if kind not in ("int", "float"):
                        elements = []
                        break
                    elements.append((kind, _bounds(meta)))
                if elements:
                    found.append(Lever(path, "tuple", elements=tuple(elements), default=default, siblings=required))
                continue
            kind, meta, choices = _scalar_kind(annotation)
            if kind is None:
                continue
            found.append(Lever(path, kind, _bounds([*info.metadata, *meta]), choices, default=default,
                               siblings=required))

    walk(CellConfig, CellConfig(), ())
    return found


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def _log_uniform(rng: random.Random, lo: float, hi: float) -> float:
    lo, hi = max(lo, 1e-300), min(hi, sys.float_info.max)
    if hi <= lo:
        return lo
    return math.exp(rng.uniform(math.log(lo), math.log(hi)))


def extreme_float(rng: random.Random, b: Bounds) -> float:
    """A float at or near one of the bounds, or log-uniform within them (huge on an open side)."""
    options: list[float] = []
    if b.lo is not None:
        options.append(math.nextafter(b.lo, math.inf) if b.lo_open else b.lo)
        options.append(b.lo + rng.choice(TINY) if b.lo == 0 else b.lo + abs(b.lo) * rng.choice((1e-12, 1e-6, 1e-3)))
    else:
        options += [-rng.choice(HUGE), -rng.choice(TINY)]
    if b.hi is not None:
        options.append(math.nextafter(b.hi, -math.inf) if b.hi_open else b.hi)
        options.append(b.hi - abs(b.hi) * rng.choice((1e-12, 1e-6, 1e-3)) if b.hi else -rng.choice(TINY))
    else:
        options += [rng.choice(HUGE), rng.choice(HUGE)]
    lo = b.lo if b.lo is not None else -sys.float_info.max
    hi = b.hi if b.hi is not None else sys.float_info.max
    if lo >= 0:
        options.append(_log_uniform(rng, lo if lo > 0 else 1e-300, hi))
    elif hi <= 0:
        options.append(-_log_uniform(rng, -hi if hi < 0 else 1e-300, -lo))
    else:
        options.append(rng.choice((-1, 1)) * _log_uniform(rng, 1e-300, hi if hi > 0 else -lo))
    value = rng.choice(options)
    # keep it valid: inside the bounds (an addition may have rounded onto an open bound)
    if b.lo is not None and (value < b.lo or (b.lo_open and value <= b.lo)):
        value = math.nextafter(b.lo, math.inf)
    if b.hi is not None and (value > b.hi or (b.hi_open and value >= b.hi)):
        value = math.nextafter(b.hi, -math.inf)
    return value


def extreme_int(rng: random.Random, b: Bounds) -> int:
    lo = math.floor(b.lo) + (1 if b.lo_open and b.lo == math.floor(b.lo) else 0) if b.lo is not None else None
    hi = math.ceil(b.hi) - (1 if b.hi_open and b.hi == math.ceil(b.hi) else 0) if b.hi is not None else None
    options: list[int] = []
    options += [lo, lo + 1] if lo is not None else [-MAX_TOML_INT - 1, -(2**31)]
    options += [hi, hi - 1] if hi is not None else [MAX_TOML_INT, 2**31, 2**53]
    low, high = lo if lo is not None else -(2**62), hi if hi is not None else 2**62
    if low >= 0 and high > low:
        options.append(round(_log_uniform(rng, max(low, 1), high)))
    else:
        options.append(rng.randint(low, high))
    value = rng.choice(options)
    return max(low, min(high, value)) if lo is not None or hi is not None else value


def extreme_value(rng: random.Random, lever: Lever) -> Any:
    if lever.kind == "float":
        return extreme_float(rng, lever.bounds)
    if lever.kind == "int":
        return extreme_int(rng, lever.bounds)
    if lever.kind == "bool":
        return not lever.default if isinstance(lever.default, bool) else rng.random() < 0.5
    if lever.kind == "literal":
        return rng.choice(lever.choices)
    # a tuple: one element (sometimes all) at an extreme, the others as the default
    values = list(lever.default) if isinstance(lever.default, (tuple, list)) else [0] * len(lever.elements)
    chosen = range(len(values)) if rng.random() < 0.3 else [rng.randrange(len(values))]
    for i in chosen:
        kind, bounds = lever.elements[i]
        values[i] = extreme_int(rng, bounds) if kind == "int" else extreme_float(rng, bounds)
    return values


# ------------------------------------------------------------------------------------------------
# TOML text (tables of scalars and arrays: all a case needs)
# ------------------------------------------------------------------------------------------------


def toml_dumps(values: dict[str, Any]) -> str:
    """A TOML document from dotted keys: one [table] per parent path."""
    tables: dict[str, list[str]] = {}
    for dotted, value in values.items():
        table, _, leaf = dotted.rpartition(".")
        tables.setdefault(table, []).append(f"{leaf} = {toml_value(value)}")
    lines: list[str] = []
    for table, entries in tables.items():
        if table:
            lines.append(f"[{table}]")
        lines += entries
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# One case
# ------------------------------------------------------------------------------------------------


def _fault_time(rng: random.Random) -> str:
    return rng.choice(("0", "0.0", "1e-300", "5e-324", "0.1", "1", "5", "30", "1200", "1e15", "1e300",
                       "1.7976931348623157e308"))


def _fault_spec(rng: random.Random) -> str:
    return f"{rng.choice(FAULT_NAMES)}@{_fault_time(rng)}"


@dataclass
class ValuesCase:
    index: int
    config: dict[str, Any]  # dotted key -> value
    cli: list[str]  # the arguments after `cell run` but --config / --out / --json
    full: bool  # a whole assembly (no pinned max_sim_time_s): the longer limit
    limit_s: float
    chosen: tuple[str, ...] = ()  # the config keys drawn at extremes (not the pinned sim time)

    @property
    def toml(self) -> str:
        return toml_dumps(self.config)

    def levers(self) -> list[str]:
        """What the case set (config keys and CLI options), for grouping the failures."""
        extra = ["run.faults"] if "run.faults" in self.config else []
        return [*self.chosen, *extra, *(a for a in self.cli if a.startswith("--") and a != "--seed")] + (
            ["--seed extreme"] if "--seed" in self.cli and int(self.cli[self.cli.index("--seed") + 1]) in
            (0, 2**32 - 1, -1, 2**32, 2**63, 2**64) else [])


def values_case(seed: int, index: int, all_levers: list[Lever]) -> ValuesCase:
    """Case `index`: 1-4 config keys at extremes, CLI numbers at extremes, the sim time pinned short
    (but in FULL_SHARE of the cases)."""
    rng = random.Random(f"safe_stop-values:{seed}:{index}")
    config: dict[str, Any] = {}
    picked = rng.sample(all_levers, rng.randint(1, 4))
    for lever in picked:
        config[lever.key] = extreme_value(rng, lever)
    chosen = tuple(config)
    for lever in picked:
        for key, value in lever.siblings:
            config.setdefault(key, value)
    cli: list[str] = []
    roll = rng.random()
    # mostly the valid extremes; the invalid neighbours now and then (they must be refused cleanly)
    seed_value = (rng.choice((0, 0, 2**32 - 1, 2**32 - 1, -1, 2**64)) if roll < 0.3 else rng.randint(1, 30))
    cli += ["--seed", str(seed_value)]
    if rng.random() < 0.3:
        for _ in range(rng.randint(1, 2)):
            cli += ["--fault", _fault_spec(rng)]
    if rng.random() < 0.1:
        config["run.faults"] = [_fault_spec(rng)]
    if rng.random() < 0.25:
        at = rng.choice(("0", "1e-300", "1", "5", "10", "1e15", "1e300", "inf"))
        hold = rng.choice(("0", "1e-300", "0.1", "1", "10", "100", "1200", "1e6", "1e12", "1e300", "inf"))
        cli += ["--pause-at", f"{at}:{hold}"]
    if rng.random() < 0.1:
        cli += ["--profile", rng.choice(("paper", "optimised"))]
    full = rng.random() < FULL_SHARE
    if not full and "run.max_sim_time_s" not in config:
        config["run.max_sim_time_s"] = round(rng.uniform(*SHORT_SIM_S), 1)
    sim_s = config.get("run.max_sim_time_s")
    long_run = full or (isinstance(sim_s, (int, float)) and sim_s > SHORT_SIM_S[1])
    return ValuesCase(index, config, cli, full, FULL_LIMIT_S if long_run else SHORT_LIMIT_S, chosen)
