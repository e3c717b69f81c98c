"""Ground truth of the simulated cell, for the runner, the evaluator and the log (never for leaves)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from devices.sim.config import SimConfig
from devices.sim.geometry import angle_between_deg
from devices.sim.glue import Glue, SimUvLamp, SimVacuum
from devices.sim.stages import SimStage
from devices.sim.world import World


def assembly_truth(cfg: SimConfig, world: World, glue: Glue,
                   ltmi_errors_um: Sequence[float] = ()) -> dict[str, float | int | bool]:
    """The assembly's errors now.

    center_um: distance of A's inner-circle centre (on its lower surface) from B's hole axis (the line through
    B's counterbore-floor centre along B's normal);
    gap_um: distance of A's lower-surface centre above B's counterbore floor plane;
    depth_um: gap_um minus the target glue gap; attitude_deg: angle between A's and B's normals;
    collisions: contact episodes of A's lower surface with B; released_uncured (A let go before the cure,
    shifted), lost_by_fault (A came off the sucker by a fault, a vacuum loss, not by a command), bonded, cured.
    What the cell could not know: a_thickness_um (A's true thickness), a_bow_um (A's true bow), and, given
    the LTMI's readings' true errors `ltmi_errors_um` (reading minus the true height at the spot's centre),
    ltmi_readings, ltmi_error_um_max (the largest in magnitude, signed) and ltmi_error_um_rms.
    """
    a, b = world.a_pose(), world.b_pose()
    offset = a.origin_mm - b.origin_mm
    center_um = float(np.linalg.norm(offset - np.dot(offset, b.normal) * b.normal)) * 1000.0
    gap_um = world.gap_um()
    errors = np.asarray(ltmi_errors_um, dtype=float)
    worst = float(errors[np.argmax(np.abs(errors))]) if errors.size else 0.0
    unknown: dict[str, float | int | bool] = {
        "a_thickness_um": float(world.as_made.a_thickness_um), "a_bow_um": float(world.as_made.a_bow_um),
        "ltmi_readings": int(errors.size), "ltmi_error_um_max": worst,
        "ltmi_error_um_rms": float(np.sqrt(np.mean(errors**2))) if errors.size else 0.0,
    }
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
        **unknown,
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
