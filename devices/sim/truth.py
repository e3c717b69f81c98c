"""Ground truth of the simulated cell, for the runner, the evaluator and the log (never for leaves)."""

from __future__ import annotations

import math

import numpy as np

from devices.sim.config import SimConfig
from devices.sim.geometry import angle_between_deg
from devices.sim.glue import Glue, SimUvLamp, SimVacuum
from devices.sim.stages import SimStage
from devices.sim.world import World


def assembly_truth(cfg: SimConfig, world: World, glue: Glue) -> dict[str, float | int | bool]:
    """The assembly's errors now.

    center_um: x-y distance between A's inner-circle centre (lower surface) and B's inner-hole centre;
    gap_um: distance of A's lower-surface centre above B's counterbore floor plane;
    depth_um: gap_um minus the target glue gap; attitude_deg: angle between A's and B's normals;
    collisions: contact episodes of A's lower surface with B; released_uncured (A let go before the cure,
    shifted), lost_by_fault (A came off the sucker by a fault, a vacuum loss, not by a command), bonded, cured.
    """
    a, b = world.a_pose(), world.b_pose()
    center_um = math.hypot(*(a.origin_mm[:2] - b.origin_mm[:2])) * 1000.0
    gap_um = world.gap_um()
    return {
        "center_um": float(center_um),
        "depth_um": float(gap_um - cfg.glue.target_gap_um),
        "gap_um": float(gap_um),
        "attitude_deg": float(angle_between_deg(a.normal, b.normal)),
        "collisions": int(world.collisions),
        "released_uncured": bool(world.released_uncured),
        "lost_by_fault": bool(world.lost_by_fault),
        "bonded": bool(glue.bonded),
        "cured": bool(glue.cured),
    }


def _xyz(prefix: str, v: np.ndarray, unit: str) -> dict[str, float]:
    return {f"{prefix}_{k}{unit}": float(c) for k, c in zip("xyz", v, strict=True)}


def state_truth(
    world: World, glue: Glue, stages: dict[str, SimStage], uv: SimUvLamp, vacuum: SimVacuum, t_ns: int
) -> dict[str, float]:
    """Every physical state as plain floats (mm, deg, s; flags as 0/1) for logging."""
    a, b = world.a_pose(), world.b_pose()
    out: dict[str, float] = {"t_s": t_ns / 1e9}
    out |= _xyz("a_center", a.origin_mm, "_mm") | _xyz("a_normal", a.normal, "")
    out |= _xyz("b_center", b.origin_mm, "_mm") | _xyz("b_normal", b.normal, "")
    for name, stage in stages.items():
        for axis, value in stage.true_position().items():
            unit = "_deg" if axis.startswith("theta") else "_mm"
            out[f"{name}_{axis}{unit}"] = float(value)
    out["uv_dose_s"] = float(uv.dose_s())
    out["vacuum_on"] = float(vacuum.is_on())
    out["a_held"] = float(world.a_held())
    out["glue_cured"] = float(glue.cured)
    out["glue_bonded"] = float(glue.bonded)
    out["collisions"] = float(world.collisions)
    return out
