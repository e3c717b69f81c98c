"""What the front (C2) and side (C3) cameras see: B's back-lit silhouette, A's and its sucker's when they are
in the field, or the calibration ball's.

C2 and C3 are fixed, rotated by their true (paper-calibrated) angles against W1, orthographic. In the ideal
world B's edge is a perfect endless straight edge; with the paper world's side-view errors (a SideEdge from
devices.sim.side_edge) it is the silhouette of B's true rim: curved by a tilt toward the camera, with
chamfer, burrs and roughness, each column blurred by the defocus of the rim point that forms it. A and the
sucker (devices.sim.side_slab) are drawn from A's true pose and size as made, through the same projection,
blur and light, and in the paper world with the same defocus: the focal plane is where the lens's own
focusing puts it (on B's edge, [sim.errors.side_views] focus), or where the focus stage W2 / W3 moved it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from devices.sim.config import PartsConfig, SideCameraConfig
from devices.sim.frame_conditions import FrameConditions
from devices.sim.geometry import Pose
from devices.sim.part_tolerances import AsMadeParts
from devices.sim.render import NoiseBank, finish, illumination_field, paint_half_plane, paint_ring
from devices.sim.side_edge import EdgeProfile, SideEdge, edge_profile, paint_edge
from devices.sim.side_slab import Defocus, SlabEdges, SlabView


def camera_rotation(beta_deg: Sequence[float]) -> np.ndarray:
    """R = Rz(beta_z) Ry(beta_y) Rx(beta_x) of a camera against W1, from (beta_x, beta_y, beta_z) in deg."""
    bx, by, bz = beta_deg
    matrix: np.ndarray = Rotation.from_euler("ZYX", [bz, by, bx], degrees=True).as_matrix()
    return matrix


class SideView:
    """Renders C2 (front, optic axis along +y) or C3 (side, along +x) frames: B's silhouette.

    B's edge is the trace of B's top-surface plane in the camera's mid-plane through B's top centre, so
    its image angle from +u toward +v is atan(n'_x / n'_z) (C2) or atan(n'_y / n'_z) (C3), n' = R @ n_B.
    That is the true edge angle in both worlds; with `edge` (the paper world's side-view errors, drawn per
    trial) the frame shows B's rim as made instead of the ideal straight edge.
    """

    def __init__(self, cfg: SideCameraConfig, kind: Literal["c2", "c3"], view_centre_mm: np.ndarray,
                 parts: PartsConfig, noise: NoiseBank, edge: SideEdge | None = None,
                 a_part: AsMadeParts | None = None) -> None:
        self._cfg, self._kind, self._parts, self._noise, self._edge = cfg, kind, parts, noise, edge
        self._view_centre = np.asarray(view_centre_mm, dtype=float)
        self.rotation = camera_rotation(cfg.beta_deg)
        self._illumination = illumination_field(cfg.shape, cfg.illumination_gradient)
        # A and its sucker (None: a view of B alone).
        self._slab = (SlabView(a_part, self.rotation, 0 if kind == "c2" else 1, self._view_centre, cfg.shape,
                               cfg.um_per_px, cfg.blur_sigma_px) if a_part is not None else None)

    def project_px(self, point_mm: np.ndarray) -> tuple[float, float]:
        """(u, v) px of a world point (mm), no offsets: q = R @ (p - view centre), u = uc + q_lateral / px,
        v = vc - q_z / px, with q_lateral = q_x (C2) or q_y (C3)."""
        cfg = self._cfg
        rows, cols = cfg.shape
        mm_per_px = cfg.um_per_px / 1000.0
        q = self.rotation @ (np.asarray(point_mm, dtype=float) - self._view_centre)
        lateral = q[0] if self._kind == "c2" else q[1]
        u = (cols - 1) / 2.0 + lateral / mm_per_px
        v = (rows - 1) / 2.0 - q[2] / mm_per_px
        return float(u), float(v)

    def edge_px_and_angle(self, b: Pose) -> tuple[float, float, float]:
        """(u, v) of B's top centre and the edge angle (rad, from +u toward +v) in this view, no offsets."""
        top = b.origin_mm + self._parts.b_counterbore_depth_mm * b.normal
        u, v = self.project_px(top)
        n = self.rotation @ b.normal
        n_lateral = n[0] if self._kind == "c2" else n[1]
        return u, v, math.atan(n_lateral / n[2])

    def edge_profile(self, b: Pose, offset_px: tuple[float, float] = (0.0, 0.0),
                     focus_mm: float | None = None) -> EdgeProfile:
        """B's silhouette edge per column (rows, blur, depth of the rim point) with the paper world's rim,
        the focal plane at `focus_mm` (None: where the lens's own focusing puts it).

        Raises ValueError without one (the ideal world's edge is the straight one of `edge_px_and_angle`).
        """
        if self._edge is None:
            raise ValueError("This view has no side-view errors: its edge is the ideal straight one")
        cfg = self._cfg
        top = b.origin_mm + self._parts.b_counterbore_depth_mm * b.normal
        radius_mm = self._parts.b_outer_radius_mm - self._edge.rim.chamfer_mm
        return edge_profile(self._edge, radius_mm, self.rotation @ b.rotation,
                            self.rotation @ (top - self._view_centre), 0 if self._kind == "c2" else 1,
                            cfg.shape, cfg.um_per_px, offset_px, cfg.blur_sigma_px, focus_mm)

    def autofocus_mm(self, b: Pose) -> float:
        """Where the lens's own focusing puts the focal plane with B at pose `b`: its depth from the view's
        mid-plane (+ away from the camera), mm; 0 in the ideal world (whose lens has no defocus)."""
        return 0.0 if self._edge is None else self.edge_profile(b).focus_mm

    def render(self, b: Pose, cond: FrameConditions, rng: np.random.Generator, *, a: Pose | None = None,
               sucker: Pose | None = None, focus_mm: float | None = None) -> np.ndarray:
        """One (rows, cols) uint8 frame of B at pose `b`, with A at pose `a` (its lower-face frame) and the
        sucker's end at `sucker` where they are in the field; `focus_mm`: the focal plane's depth where the
        focus stage put it (None: the lens's own focusing)."""
        cfg = self._cfg
        level = cfg.body_level * cond.light
        img = np.full(cfg.shape, cfg.background_level * cond.light, dtype=np.float32)
        defocus: Defocus | None = None
        if self._edge is None:
            u, v, angle = self.edge_px_and_angle(b)
            paint_half_plane(img, u + cond.offset_px[0], v + cond.offset_px[1], angle, cfg.blur_sigma_px, level)
        else:
            profile = self.edge_profile(b, cond.offset_px, focus_mm)
            paint_edge(img, profile, level)
            defocus = Defocus(profile.focus_mm, self._edge.depth_of_field_mm, self._edge.blur_px_per_mm)
        if self._slab is not None and a is not None:
            self._slab.paint_slab(img, self._slab.slab_edges(a, cond.offset_px, defocus), level)
        if self._slab is not None and sucker is not None:
            self._slab.paint_sucker(img, sucker, cond.offset_px, defocus, level)
        return finish(img, self._illumination, self._noise.sample(rng, cfg.noise_sigma_levels))

    def slab_edges(self, a: Pose, offset_px: tuple[float, float] = (0.0, 0.0), b: Pose | None = None,
                   focus_mm: float | None = None) -> SlabEdges:
        """Truth for tests: A's band (devices.sim.side_slab.SlabEdges) in this view with A at `a`, blurred as
        `render` blurs it (B's pose `b` sets the lens's own focus when `focus_mm` is None)."""
        if self._slab is None:
            raise ValueError("This view draws no A (built without the parts as made)")
        defocus = None
        if self._edge is not None:
            focus = focus_mm if focus_mm is not None else (self.autofocus_mm(b) if b is not None else 0.0)
            defocus = Defocus(focus, self._edge.depth_of_field_mm, self._edge.blur_px_per_mm)
        return self._slab.slab_edges(a, offset_px, defocus)

    def render_ball(self, centre_mm: np.ndarray, radius_mm: float, level: float, cond: FrameConditions,
                    rng: np.random.Generator) -> np.ndarray:
        """One frame of the calibration ball alone (B taken off): the orthographic silhouette of a sphere
        is a disc of its radius about the projection of its centre, dark on the back-light."""
        cfg = self._cfg
        u, v = self.project_px(centre_mm)
        radius_px = radius_mm * 1000.0 / cfg.um_per_px
        img = np.full(cfg.shape, cfg.background_level * cond.light, dtype=np.float32)
        paint_ring(img, u + cond.offset_px[0], v + cond.offset_px[1], radius_px, None, cfg.blur_sigma_px,
                   level * cond.light)
        return finish(img, self._illumination, self._noise.sample(rng, cfg.noise_sigma_levels))
