"""Planning a campaign: the list of `TrialSpec`s that a campaign runs.

A `TrialSpec` is plain, picklable data (the config as a dict, the trial seed, the log path), so that a local
process pool and a Dask cluster take it alike. Trial seeds come from the campaign seed through numpy's
`SeedSequence` (`trial_seeds`), so a campaign is reproducible and any of its trials can be re-run alone with
`cell run --seed <trial seed>`. A sweep (`parse_sweep`, `sweep_points`) runs the same trial seeds at every
point of a grid of config overrides: the points are compared on the same initial poses, stains and
disturbances.
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cell.config import CellConfig, ConfigError, with_overrides

MAX_TRIALS = 100_000  # trials x sweep points of one campaign


class CampaignError(ValueError):
    """A campaign that cannot be planned or run as asked (bad sweep, bad worker count, missing engine)."""


@dataclass(frozen=True)
class TrialSpec:
    """One trial: everything a worker needs, as plain data (pickles for a process pool and for Dask)."""

    point: int  # index of the sweep point (0 without a sweep)
    trial: int  # index of the trial within its point
    seed: int  # the trial seed (`cell run --seed` reproduces the trial)
    config: dict[str, Any]  # CellConfig.model_dump(mode="json"), overrides applied
    out: str  # the trial's MCAP log
    faults: tuple[str, ...] = ()
    overrides: dict[str, Any] = field(default_factory=dict)  # the sweep point, for the record


def trial_seeds(seed: int, trials: int) -> list[int]:
    """`trials` distinct trial seeds (uint32), a deterministic function of the campaign seed.

    The first n seeds of a campaign are the same whatever its length, so a longer campaign extends a shorter.
    """
    if seed < 0:
        raise CampaignError(f"campaign seed must be >= 0, got {seed}")
    words = trials
    while True:
        drawn = np.random.SeedSequence(seed).generate_state(words, dtype=np.uint32).tolist()
        seeds = list(dict.fromkeys(int(v) for v in drawn))[:trials]  # distinct, in order (a prefix of a longer draw)
        if len(seeds) == trials:
            break
        words += trials - len(seeds)  # a collision (rare): draw a few more words
    return seeds


def _split_values(text: str) -> list[str]:
    """Split on commas outside quotes and brackets (so `"a,b"` and `[1, 2]` stay whole)."""
    parts: list[str] = []
    current: list[str] = []
    depth, quote = 0, ""
    for char in text:
        if quote:
            if char == quote:
                quote = ""
        elif char in "\"'":
            quote = char
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth -= 1
        elif char == "," and depth == 0:
            parts.append("".join(current).strip())
            current = []
            continue
        current.append(char)
    parts.append("".join(current).strip())
    return parts


def parse_scalar(text: str) -> Any:
    """A sweep value as a TOML value (`0.1`, `3`, `true`, `"x"`, `[1, 2]`); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.\-/]*", text):
            return text  # e.g. run.profile=paper,optimised
        raise CampaignError(f"sweep value {text!r} is not a TOML value (quote strings: '\"{text}\"')") from None


def parse_sweep(text: str) -> tuple[str, list[Any]]:
    """`key=v1,v2,...` -> (dotted key, values)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise CampaignError(f"--sweep expects key=v1,v2,... (e.g. control.centre.kp=0.04,0.05), got {text!r}")
    items = _split_values(values)
    if any(not item for item in items):
        raise CampaignError(f"--sweep {key}: empty value in {values!r}")
    return key, [parse_scalar(item) for item in items]


def sweep_points(sweeps: Sequence[tuple[str, Sequence[Any]]]) -> list[dict[str, Any]]:
    """The grid of several sweeps (their product, first key varying slowest); [{}] without a sweep."""
    keys = [key for key, _ in sweeps]
    duplicated = sorted(k for k, n in Counter(keys).items() if n > 1)
    if duplicated:
        raise CampaignError(f"--sweep: key {duplicated[0]!r} given more than once (list all its values in one)")
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in sweeps))]


def point_label(overrides: dict[str, Any]) -> str:
    """`key=value key=value`, or `default` for the point without overrides."""
    return " ".join(f"{k}={_toml_text(v)}" for k, v in overrides.items()) or "default"


def _toml_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    return str(value)


def plan_campaign(config: CellConfig, seed: int, trials: int, out: Path, *,
                  sweeps: Sequence[tuple[str, Sequence[Any]]] = (), faults: Sequence[str] = ()) -> list[TrialSpec]:
    """The trials of a campaign, every sweep point validated up front (ConfigError names a bad key/value).

    Logs: `out/trial-<i>-seed<s>.mcap`; with a sweep, `out/point-<k>/trial-....mcap` per point.
    """
    if trials < 1:
        raise CampaignError(f"--trials must be at least 1, got {trials}")
    n_points = math.prod(len(values) for _, values in sweeps)
    if trials * n_points > MAX_TRIALS:
        grid = f" x {n_points} sweep points" if sweeps else ""
        raise CampaignError(f"--trials {trials}{grid} is {trials * n_points} trials; a campaign runs at most "
                            f"{MAX_TRIALS}")
    seeds = trial_seeds(seed, trials)
    points = sweep_points(sweeps)
    width = max(3, len(str(trials - 1)))
    specs = []
    for k, overrides in enumerate(points):
        try:
            point_config = with_overrides(config, overrides) if overrides else config
        except ConfigError as error:
            raise ConfigError(f"--sweep {point_label(overrides)}: {error}") from None
        data = point_config.model_dump(mode="json")
        folder = out / f"point-{k:02d}" if sweeps else out
        for i, trial_seed in enumerate(seeds):
            specs.append(TrialSpec(k, i, trial_seed, data, str(folder / f"trial-{i:0{width}d}-seed{trial_seed}.mcap"),
                                   tuple(faults), dict(overrides)))
    return specs
