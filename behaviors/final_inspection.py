"""The optimised profile's inspections: the depth after the cure, and after the release A's and B's planes
from the LTMI with A's centre from the top view: the cell's own final figures (`measured`).

The paper (and the paper profile) reports the controllers' last errors before the cure. Here the part is
measured as it is after the release, by the sensor that measures each figure best: the depth from A's upper
plane and B's floor (the floor measured before A covered it, carried over by B's top surface, which A never
covers), the attitude as the angle between A's and B's LTMI normals, the centre from the top view.
"""

from __future__ import annotations

import numpy as np
import py_trees
from py_trees.common import Status
from py_trees.composites import Selector, Sequence

from behaviors.b_plane import b_top_point
from behaviors.imaging import GrabFrame
from behaviors.leaf import CellLeaf
from behaviors.ltmi import PointFn
from behaviors.measure import FitACentre, MatchACentre
from behaviors.motion import MoveStage
from behaviors.params import ProcessParams
from behaviors.planning import centre_error_um, plane_z_mm
from behaviors.stages import guide_point, ltmi_point
from perception import attitude

Behaviour = py_trees.behaviour.Behaviour
RESULT_FRAMES = 4  # top-view frames averaged for the final centre: vibration moves single frames


def _same_xy(key: str) -> PointFn:
    def point(leaf: CellLeaf, attempt: int) -> tuple[float, float]:
        xy = leaf.get(key)
        return float(xy[0]), float(xy[1])

    return point


class DepthAfterCure(CellLeaf):
    """A's upper surface after the cure (LTMI at the depth point, A still held): `depth/after_cure_um`, the
    gap's error against the target with the glue's shrinkage done (um)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("depth/cured_point", "depth/cured_target_z_mm"),
                         writes=("depth/after_cure_um",))

    def update(self) -> Status:
        error_um = (self.get("depth/cured_point")[2] - self.get("depth/cured_target_z_mm")) * 1000.0
        self.set("depth/after_cure_um", float(error_um))
        self.feedback_message = f"depth after the cure {error_um:+.2f} um"
        return Status.SUCCESS


def depth_after_cure(process: ProcessParams) -> Behaviour:
    """LTMI at the depth servo's point once the glue is cured, before the vacuum lets go."""
    return Sequence("MeasureAfterCure", memory=True, children=[
        ltmi_point("ReadCuredDepth", _same_xy("depth/point_xy"), "depth/cured_point", ("depth/point_xy",),
                   process.ltmi_retries, process.ltmi_samples_depth),
        DepthAfterCure("DepthAfterCure"),
    ])


class ComputeFinalPlanes(CellLeaf):
    """A's and B's planes after the release: `final/depth_um` (gap at B's centre minus the glue gap, um),
    `final/attitude_deg` (angle between the normals, deg) and `final/a_normal`.

    The floor at B's centre is the plane through the floor point with B's normal now; W1's z and the LTMI's
    zero have moved since, by what B's top plane now shows at the reference point against its reading then.
    """

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("final/a_p1", "final/a_p2", "final/a_p3", "final/b_p1", "final/b_p2",
                                      "final/b_p3", "b/floor_point", "b/top_ref_point", "b/center_mm",
                                      "a/thickness_mm"),
                         writes=("final/depth_um", "final/attitude_deg", "final/a_normal", "final/a_top_z_mm"))

    def update(self) -> Status:
        n_a = attitude.normal_from_points(*(np.asarray(self.get(f"final/a_p{i}")) for i in (1, 2, 3)))
        n_b = attitude.normal_from_points(*(np.asarray(self.get(f"final/b_p{i}")) for i in (1, 2, 3)))
        b_centre = self.get("b/center_mm")
        centre = (float(b_centre[0]), float(b_centre[1]))
        ref = self.get("b/top_ref_point")
        shift_mm = plane_z_mm(self.get("final/b_p2"), tuple(n_b), (ref[0], ref[1])) - ref[2]
        floor_mm = plane_z_mm(self.get("b/floor_point"), tuple(n_b), centre) + shift_mm
        a_top_mm = plane_z_mm(self.get("final/a_p2"), tuple(n_a), centre)
        gap_um = (a_top_mm - float(self.get("a/thickness_mm")) - floor_mm) * 1000.0
        depth_um = gap_um - self.ctx.process.glue_gap_um
        attitude_deg = attitude.tilt_between_deg(n_a, n_b)
        self.set("final/depth_um", float(depth_um))
        self.set("final/attitude_deg", float(attitude_deg))
        self.set("final/a_normal", tuple(float(c) for c in n_a))
        self.set("final/a_top_z_mm", float(a_top_mm))
        self.perception("final_planes", True, "", {"depth_um": depth_um, "attitude_deg": attitude_deg,
                                                   "a_normal": list(n_a), "b_normal": list(n_b),
                                                   "reference_shift_um": shift_mm * 1000.0}, {})
        self.feedback_message = f"depth {depth_um:+.2f} um, attitude {attitude_deg:.3f} deg"
        return Status.SUCCESS


class RecordFinalMeasured(CellLeaf):
    """The cell's final figures after the release: centre (um, top view), depth (um) and attitude (deg) from
    the LTMI planes, and the depth after the cure (um)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, reads=("a/center_px", "b/center_px", "a/normal", "final/depth_um",
                                      "final/attitude_deg", "depth/after_cure_um", "depth/error_um"),
                         writes=("measured",))

    def update(self) -> Status:
        centre = centre_error_um(self)
        measured = {"center_um": float(np.hypot(*centre)), "depth_um": float(self.get("final/depth_um")),
                    "attitude_deg": float(self.get("final/attitude_deg")),
                    "depth_before_cure_um": float(self.get("depth/error_um")),
                    "depth_after_cure_um": float(self.get("depth/after_cure_um"))}
        self.set("measured", measured)
        self.feedback_message = ", ".join(f"{k} {v:.3f}" for k, v in measured.items())
        return Status.SUCCESS


def _view_result(leaf: CellLeaf) -> dict[str, float]:
    view = leaf.get("w1/view_b")
    return {"x": float(view["x"]), "y": float(view["y"]), "z": float(leaf.get("final/a_top_z_mm"))}


def final_inspection(process: ProcessParams, a_radius_mm: float, a_samples: int) -> Behaviour:
    """After the release: LTMI on A's upper surface (P1..P3 at `a_radius_mm` round B's centre, where A now is,
    `a_samples` readings each: the nearer A's rim, the less A's bow lifts them) and on B's top, then the top
    view over B, focused on A's upper surface from the LTMI's height, for A's centre, from frames averaged."""
    samples = process.ltmi_samples_depth
    points: list[Behaviour] = [
        ltmi_point(f"FinalA{i}", guide_point("b/center_mm", i, a_radius_mm), f"final/a_p{i}",
                   ("b/center_mm",), process.ltmi_retries, a_samples) for i in (1, 2, 3)]
    points += [ltmi_point(f"FinalB{i}", b_top_point(i), f"final/b_p{i}", ("b/center_mm",), process.ltmi_retries,
                          samples) for i in (1, 2, 3)]
    return Sequence("FinalInspection", memory=True, children=[
        *points, ComputeFinalPlanes("FinalPlanes"),
        # The top view over B, its focal plane (W1's z) on A's upper surface as the LTMI just measured it: no
        # focus sweep (whose contrast curve a textured, unevenly lit scene can leave too flat to trust).
        MoveStage("ViewResult", "w1", _view_result, reads=("w1/view_b", "final/a_top_z_mm")),
        GrabFrame("GrabResult", "c1", "top/frame", average_frames=RESULT_FRAMES),
        Selector("MeasureResult", memory=True, children=[MatchACentre("MatchResult"), FitACentre("FitResult")]),
        RecordFinalMeasured("RecordMeasured"),
    ])
