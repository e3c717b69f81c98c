"""`cell reperceive`: re-run perception on the frames a log kept, with the current or changed parameters.

Every decision frame in a log (a `/camera/<c>/full` message whose frame_id is "<camera>:<why>:<leaf>",
cropped to `roi_px`) is judged again by the same leaf's `judge()`, built from the new config and the
log's calibration, and compared with the decision the run took (`/perception` of that leaf, same tick).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from behaviors.context import Preparation
from behaviors.measure import JudgingLeaf
from cell.config import CellConfig, config_from_dict
from cell.tree import assembly_tree
from logs.images import decode_image, frame_camera_and_reason
from logs.reader import LogContents, LogError
from perception.calibration import CellCalibration

_NOMINAL = Preparation((0.0, 0.0), 0.0, (0.0, 0.0), 0.0)  # the judges do not use it


@dataclass(frozen=True)
class Redecision:
    """One logged decision judged again."""

    tick: int
    leaf: str
    camera: str
    was_ok: bool | None
    was_reason: str
    now_ok: bool
    now_reason: str
    shift_px: float | None  # how far the measured centre (or edge) moved, px

    @property
    def differs(self) -> bool:
        return self.was_ok is not None and self.was_ok != self.now_ok


class LogMetadataError(LogError):
    """The log lacks metadata that `cell rerun` / `cell reperceive` need, or has it unreadable."""


def logged_field(contents: LogContents, name: str, key: str) -> str:
    """Field `key` of the log's metadata record `name` ("microcell", "config", "calibration").

    LogMetadataError, naming the log, if it is missing: a run cut off before its metadata was written
    (`cell run` writes it first) or a log not written by `cell run`.
    """
    record = contents.metadata.get(name)
    if record is None:
        why = ("the run was cut off before its metadata was written" if contents.truncated
               else "not a log written by `cell run`?")
        raise LogMetadataError(f"{contents.source}: the log has no {name} metadata ({why})")
    value = record.get(key)
    if not isinstance(value, str):
        raise LogMetadataError(f"{contents.source}: the log's {name} metadata has no {key!r} field "
                               f"(not a log written by `cell run`?)")
    return value


def logged_config(contents: LogContents) -> CellConfig:
    """The config the run used (from the log's metadata); LogMetadataError or ConfigError naming the log."""
    text = logged_field(contents, "config", "json")
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as error:
        raise LogMetadataError(f"{contents.source}: the log's config metadata is not valid JSON: {error}") from None
    if not isinstance(data, dict):
        raise LogMetadataError(f"{contents.source}: the log's config metadata is not a JSON object")
    return config_from_dict(data, f"{contents.source}: the log's config")


def logged_calibration(contents: LogContents) -> CellCalibration:
    """The calibration the run used (from the log's metadata); LogMetadataError naming the log."""
    text = logged_field(contents, "calibration", "json")
    try:
        return CellCalibration.from_json(text)
    except (ValueError, TypeError, RecursionError) as error:  # CalibrationError is a ValueError
        raise LogMetadataError(f"{contents.source}: the log's calibration metadata is unusable: {error}") from None


def _judges(config: CellConfig, cal: CellCalibration) -> dict[str, JudgingLeaf]:
    root = assembly_tree(_NOMINAL, config.process, config.control, cal)
    return {node.name: node for node in root.iterate() if isinstance(node, JudgingLeaf)}


def _shift(before: dict[str, Any], after: dict[str, Any]) -> float | None:
    if "center_px" in before and "center_px" in after:
        return float(np.hypot(*(np.asarray(after["center_px"]) - np.asarray(before["center_px"]))))
    if "offset_px" in after and "phi_deg" in before:
        return None
    return None


def reperceive(contents: LogContents, config: CellConfig | None = None) -> list[Redecision]:
    """Judge every kept decision frame again with `config` (default: the run's own) and compare."""
    config = config or logged_config(contents)
    cal = logged_calibration(contents)
    judges = _judges(config, cal)
    logged: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for payload in contents.payloads("/perception"):
        logged.setdefault((int(payload["tick"]), payload["leaf"]), []).append(payload)
    tick_of_time = {m.log_time_ns: int(m.payload["tick"]) for m in contents.iter("/tree/tick")}
    out: list[Redecision] = []
    for message in contents.iter(*[t for t in contents.topics if t.endswith("/full")]):
        camera, why = frame_camera_and_reason(message.payload)
        leaf_name = why.rpartition(":")[2]
        judge = judges.get(leaf_name)
        if judge is None:
            continue  # a flight-recorder frame, not a decision
        image = decode_image(message.payload)
        roi = message.payload.get("roi_px")
        origin = (int(roi[0]), int(roi[1])) if roi else (0, 0)
        tick = tick_of_time.get(message.log_time_ns, -1)
        now = judge.judge(image, cal, config.process, origin=origin)
        before = _logged_for(logged.get((tick, leaf_name), []), camera)
        out.append(Redecision(tick, leaf_name, camera, before.get("ok") if before else None,
                              before.get("reason", "") if before else "", now.ok, now.reason,
                              _shift(before.get("result", {}) if before else {}, now.result)))
    return out


def _logged_for(payloads: list[dict[str, Any]], camera: str) -> dict[str, Any] | None:
    """The logged decision for one frame (the edge leaf logs both views in one message)."""
    if not payloads:
        return None
    return payloads[-1]


def summarise(decisions: list[Redecision]) -> dict[str, Any]:
    """Counts and the decisions that differ, as `--json` prints them."""
    differing = [d for d in decisions if d.differs]
    shifts = [d.shift_px for d in decisions if d.shift_px is not None]
    return {
        "frames": len(decisions), "differing": len(differing),
        "max_shift_px": max(shifts) if shifts else None,
        "changes": [{"tick": d.tick, "leaf": d.leaf, "camera": d.camera, "was": d.was_reason or "ok",
                     "now": d.now_reason or "ok"} for d in differing],
    }
