"""The physical state of parts A and B, driven by the true positions of W4 and W5 in run time.

A follows W4 while the sucker holds it (through W4's misaligned axes); B follows W5 (rotations about
slightly wrong axes through a pivot below B). Once released or bonded, A rides on B. The world is brought
up to the clock lazily (`sync`), in time order: motion in steps small enough to catch every contact of
A's lower surface with B (counted, clamped, tilting A), and the scheduled events (cure, faults) at their
exact times.

Vibration (devices.sim.vibration, the `vibration` error source) displaces the bodies by at most a few um
(1 um bursts at severity 1). The sensors see it (`seen_poses`, `surfaces`, `surface_under`), and so does the
glue: A is bonded where it is relative to B at the cure moment, vibration included (`gap_um(vibrating=True)`,
`attach_a_to_b`). The contact physics (`_integrate`) and the truth stay on the rigid poses: the vibration
is an oscillation about them, so a contact that lasts (A driven onto B) is a contact of the rigid poses,
and a vibrating A can only touch B where the rigid gap is below the relative amplitude (~2 um), which is
already outside the glue's bonding range (2-25 um): the speed bound of the integrator needs no vibration
term, and the rigid steps stay exactly as they were.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from devices.clock import NS_PER_S, Clock
from devices.protocols import InterlockError
from devices.sim.config import SimConfig
from devices.sim.geometry import Annulus, Pose, circle_points, rot_axis, rot_xyz, unit, vertical_hit
from devices.sim.part_tolerances import AsMadeParts, nominal_parts
from devices.sim.stages import SimStage
from devices.sim.trial import Trial
from devices.sim.vibration import Body, Vibration

FREE_STEP_MM = 0.001  # relative travel per step near contact: contacts are resolved to this or better
CONTACT_RELEASE_MM = 0.0005  # clearance that ends a contact episode
_NEVER = 2**62


class EventSource(Protocol):
    """Something that happens at a time the world must stop at (the glue curing)."""

    def next_event_ns(self) -> int | None: ...

    def fire(self, t_ns: int) -> None: ...


@dataclass(order=True)
class _Scheduled:
    t_ns: int
    order: int
    action: Callable[[int], None] = field(compare=False)


class World:
    """A's and B's poses, contacts and attachments. World frame = W1's, mm."""

    def __init__(self, cfg: SimConfig, trial: Trial, w4: SimStage, w5: SimStage, clock: Clock,
                 as_made: AsMadeParts | None = None) -> None:
        self._cfg = cfg
        # The parts as made (the `parts` error source): their true sizes, A's bow and seat, the faces' roughness.
        self.as_made = as_made if as_made is not None else nominal_parts(cfg.parts)
        self._parts = self.as_made.parts
        self._w4, self._w5, self._clock = w4, w5, clock
        m = cfg.machine
        self._m_w4 = rot_xyz(m.w4_axes_rotation_deg)
        self._w4_start = np.asarray(m.w4_start_mm, dtype=float)
        self._a_start = np.asarray(trial.a_lower_center_mm, dtype=float)
        self._a_rotation = self.as_made.seat_rotation @ np.asarray(trial.a_rotation, dtype=float)
        self._a_slip_mm = np.zeros(3)  # A's displacement on the sucker from contacts (world)
        self._a_on_b: Pose | None = None  # A's pose in B's frame once it no longer follows W4
        self.released_uncured = False
        self.lost_by_fault = False  # A came off the sucker by a fault (vacuum loss), not by a command
        self.collisions = 0
        self._in_contact = False
        self._b0 = Pose(np.asarray(trial.b_floor_center_mm, dtype=float), np.asarray(trial.b_rotation))
        self._pivot = np.asarray(m.w5_pivot_mm, dtype=float)
        self._w5_axes = {
            "theta_x": rot_xyz(m.w5_theta_x_axis_error_deg) @ unit(m.w5_theta_x_axis),
            "theta_y": rot_xyz(m.w5_theta_y_axis_error_deg) @ unit(m.w5_theta_y_axis),
            "theta_z": rot_xyz(m.w5_theta_z_axis_error_deg) @ unit(m.w5_theta_z_axis),
        }
        self._w5_z_axis = rot_xyz(m.w5_z_axis_error_deg) @ unit(m.w5_z_axis)
        p = self._parts
        self._a_upper = Annulus("a_upper", p.a_thickness_mm, p.a_inner_radius_mm, p.a_outer_radius_mm)
        self._b_floor = Annulus("b_floor", 0.0, p.b_hole_radius_mm, p.b_counterbore_radius_mm)
        self._b_top = Annulus(
            "b_top", p.b_counterbore_depth_mm, p.b_counterbore_radius_mm, p.b_outer_radius_mm
        )
        self._rim = np.concatenate([
            circle_points(p.a_outer_radius_mm, 256), circle_points(p.a_inner_radius_mm, 96)
        ])
        self._t_ns = clock.now_ns()
        self._scheduled: list[_Scheduled] = []
        self._sources: list[EventSource] = []
        self._syncing = False
        self.vibration = Vibration.quiet()  # the cell sets the trial's own (the `vibration` error source)

    # --- poses ---
    def b_pose(self, t_ns: int | None = None) -> Pose:
        """B's counterbore-floor frame at `t_ns` (default: the world's time)."""
        q = self._w5.true_position(self._t_ns if t_ns is None else t_ns)
        # Stacked goniometer: theta_z at the bottom, theta_x on top; axes given at W5 zero.
        axes = self._w5_axes
        R = (rot_axis(axes["theta_z"], q["theta_z"]) @ rot_axis(axes["theta_y"], q["theta_y"])
             @ rot_axis(axes["theta_x"], q["theta_x"]))
        origin = self._pivot + q["z"] * self._w5_z_axis + R @ (self._b0.origin_mm - self._pivot)
        return Pose(origin, R @ self._b0.rotation)

    def a_pose(self, t_ns: int | None = None) -> Pose:
        """A's lower-surface frame at `t_ns` (default: the world's time)."""
        t = self._t_ns if t_ns is None else t_ns
        if self._a_on_b is not None:
            return self.b_pose(t).compose(self._a_on_b)
        return Pose(self._held_origin(self._w4_vector(self._w4.true_position(t))), self._a_rotation)

    def sucker_pose(self, t_ns: int | None = None) -> Pose:
        """The vacuum sucker's end on W4 at `t_ns` (default: the world's time): origin at the centre of the
        face it holds A by (A's upper-face centre while it holds A; where that would be once A is let go),
        z along W4's z axis (the tube's axis), world mm."""
        t = self._t_ns if t_ns is None else t_ns
        held = Pose(self._held_origin(self._w4_vector(self._w4.true_position(t))), self._a_rotation)
        return Pose(held.origin_mm + self._parts.a_thickness_mm * held.normal, self._m_w4)

    def a_held(self) -> bool:
        """True while A follows W4 (held by the sucker, not yet bonded or released)."""
        return self._a_on_b is None

    def _w4_vector(self, q: Mapping[str, float]) -> np.ndarray:
        return np.array([q["x"], q["y"], q["z"]])

    def _held_origin(self, w4_xyz: np.ndarray) -> np.ndarray:
        # W4's axes are rotated against W1's: a commanded W4 step moves A along M_w4 @ step.
        return self._a_start + self._a_slip_mm + self._m_w4 @ (w4_xyz - self._w4_start)

    def gap_um(self, *, vibrating: bool = False) -> float:
        """Distance from B's counterbore floor plane to A's lower-surface centre now, um (negative: below);
        `vibrating`: of the vibrated poses (what the glue bonds), else of the rigid ones (the referee's)."""
        a, b = self._vibrated_poses() if vibrating else (self.a_pose(), self.b_pose())
        return float(np.dot(b.normal, a.origin_mm - b.origin_mm)) * 1000.0

    # --- vibration ---
    def a_carrier(self) -> Body:
        """The body A vibrates with: the sucker on W4 while held, B's W5 once it rides on B."""
        return "w4" if self._a_on_b is None else "w5"

    def seen_poses(self, viewer: Body, t_ns: int | None = None) -> tuple[Pose, Pose]:
        """A's and B's poses (default: the world's time) as a sensor on body `viewer` sees them: each part
        displaced by its carrier's vibration minus the viewer's, in the world frame (the rigid poses
        themselves when nothing vibrates)."""
        t = self._t_ns if t_ns is None else t_ns
        a, b = self.a_pose(t), self.b_pose(t)
        vib = self.vibration
        if not vib.on:
            return a, b
        return (Pose(a.origin_mm + vib.relative_mm(self.a_carrier(), viewer, t), a.rotation),
                Pose(b.origin_mm + vib.relative_mm("w5", viewer, t), b.rotation))

    def _vibrated_poses(self) -> tuple[Pose, Pose]:
        """A's and B's poses now, each displaced by its own carrier's vibration (world frame)."""
        a, b = self.a_pose(), self.b_pose()
        vib = self.vibration
        if not vib.on:
            return a, b
        return (Pose(a.origin_mm + vib.displacement_mm(self.a_carrier(), self._t_ns), a.rotation),
                Pose(b.origin_mm + vib.displacement_mm("w5", self._t_ns), b.rotation))

    # --- what sensors see ---
    def surfaces(self) -> list[tuple[str, Pose, Annulus]]:
        """The faces the LTMI can see, (name, the part's pose now, the face), in the order surface_under
        takes them: A's upper face, B's counterbore floor, B's top. The poses are as the LTMI's head on W1
        sees them (vibration included: `seen_poses("w1")`)."""
        a, b = self.seen_poses("w1")
        return [(self._a_upper.name, a, self._a_upper), (self._b_floor.name, b, self._b_floor),
                (self._b_top.name, b, self._b_top)]

    def surface_offset_um(self, surface: str, local_xy_mm: np.ndarray) -> np.ndarray:
        """Height (um) of face `surface` above its plane at its local points (n, 2) mm: A's bow and each
        face's roughness (the `parts` error source; zeros in the ideal world)."""
        return self.as_made.surface_offset_um(surface, local_xy_mm)

    def surface_under(self, x_mm: float, y_mm: float) -> tuple[float, str, np.ndarray] | None:
        """The topmost surface on a vertical line at (x, y): (world z mm, name, local point), or None; the
        parts as the LTMI's head on W1 sees them (vibration included)."""
        a, b = self.seen_poses("w1")
        hits = []
        for pose, surface in ((a, self._a_upper), (b, self._b_floor), (b, self._b_top)):
            hit = vertical_hit(pose, surface, x_mm, y_mm)
            if hit is not None:
                hits.append((hit[0], surface.name, hit[1]))
        return max(hits, key=lambda h: h[0]) if hits else None

    # --- attachments ---
    def attach_a_to_b(self) -> None:
        """A stops following W4 and rides on B where it is relative to B now, vibration included (bonded,
        or let go)."""
        if self._a_on_b is None:
            a, b = self._vibrated_poses()
            self._a_on_b = b.relative(a)

    def shrink_bond(self, fraction: float) -> None:
        """The glue under the bonded A shrinks by `fraction` of its thickness (0..1): every point of A's lower
        surface comes closer to B's floor by that share of its own gap, so the gap at A's centre shrinks and
        A's tilt against B shrinks alike (a plane stays a plane under a scale along B's normal)."""
        rel = self._a_on_b
        if rel is None or fraction == 0.0:
            return
        keep = 1.0 - fraction
        origin = rel.origin_mm * np.array([1.0, 1.0, keep])
        n = rel.normal
        n_new = unit(np.array([keep * n[0], keep * n[1], n[2]]))
        axis = np.cross(n, n_new)
        sin_angle = float(np.linalg.norm(axis))
        rotation = rel.rotation
        if sin_angle > 1e-15:
            angle_deg = math.degrees(math.atan2(sin_angle, float(np.dot(n, n_new))))
            rotation = rot_axis(axis / sin_angle, angle_deg) @ rel.rotation
        self._a_on_b = Pose(origin, rotation)

    def shift_a_on_b(self, shift_b_mm: np.ndarray) -> None:
        """Move the A riding on B by `shift_b_mm` (3,), given in B's frame (a slip in B's plane: z = 0)."""
        if self._a_on_b is not None:
            self._a_on_b = Pose(self._a_on_b.origin_mm + np.asarray(shift_b_mm, dtype=float), self._a_on_b.rotation)

    def release_a(self, shift_mm: np.ndarray, uncured: bool, by_fault: bool = False) -> None:
        """The sucker lets go (commanded, or `by_fault`: a vacuum loss): A moves by `shift_mm` (world) and
        rides on B from now on."""
        if self._a_on_b is not None:
            return
        self.lost_by_fault = by_fault
        if uncured:
            self.released_uncured = True
            self._a_slip_mm = self._a_slip_mm + shift_mm
        self.attach_a_to_b()

    # --- events and time ---
    def schedule(self, t_ns: int, action: Callable[[int], None]) -> None:
        """Run `action(t)` when the world passes time t_ns."""
        self._scheduled.append(_Scheduled(t_ns, len(self._scheduled), action))
        self._scheduled.sort()

    def add_event_source(self, source: EventSource) -> None:
        self._sources.append(source)

    def sync(self, t_ns: int | None = None) -> None:
        """Bring the world up to `t_ns` (default: now): motion, contacts and events in time order."""
        t_end = self._clock.now_ns() if t_ns is None else t_ns
        if self._syncing:
            return  # an event's action may call devices, which sync: the outer sync is already on it
        self._syncing = True
        try:
            while True:
                t_ev, fire = self._next_event()
                if fire is None or t_ev > t_end:
                    break
                t_ev = max(t_ev, self._t_ns)
                self._integrate(t_ev)
                fire(t_ev)
            if t_end > self._t_ns:
                self._integrate(t_end)
        finally:
            self._syncing = False

    def _next_event(self) -> tuple[int, Callable[[int], None] | None]:
        best_t: int = _NEVER
        best: Callable[[int], None] | None = None
        if self._scheduled:
            best_t, best = self._scheduled[0].t_ns, self._fire_scheduled
        for source in self._sources:
            t = source.next_event_ns()
            if t is not None and t < best_t:
                best_t, best = t, source.fire
        return best_t, best

    def _fire_scheduled(self, t_ns: int) -> None:
        self._scheduled.pop(0).action(t_ns)

    # --- motion and contacts ---
    def _integrate(self, t_end: int) -> None:
        """Move from the world's time to t_end; near B, in steps of FREE_STEP_MM of relative travel."""
        while self._t_ns < t_end:
            t = self._t_ns
            if not self.a_held():
                self._t_ns = t_end
                return
            speed = self._relative_speed_bound_mm_s(t)
            if speed <= 0.0:
                self._t_ns = t_end
                return
            changes = [c for c in (self._w4.next_change_ns(t), self._w5.next_change_ns(t)) if c is not None]
            seg_end = min([t_end, *changes])
            clearance = self._clearance_mm(t)
            if clearance > 2.0 * FREE_STEP_MM:
                # No point of A can reach B within this travel: jump.
                dt = max(1, int((clearance - FREE_STEP_MM) / speed * NS_PER_S))
                self._t_ns = min(seg_end, t + dt)
                if self._in_contact and clearance > CONTACT_RELEASE_MM:
                    self._in_contact = False
                continue
            dt = max(1, int(FREE_STEP_MM / speed * NS_PER_S))
            t_next = min(seg_end, t + dt)
            self._step_with_contact(t, t_next)
            self._t_ns = t_next

    def _relative_speed_bound_mm_s(self, t_ns: int) -> float:
        """Upper bound of how fast any point of A moves relative to B (mm/s)."""
        v4 = self._w4.true_speed(t_ns)
        v5 = self._w5.true_speed(t_ns)
        linear = math.sqrt(v4["x"] ** 2 + v4["y"] ** 2 + v4["z"] ** 2) + v5["z"]
        omega_rad_s = math.radians(v5["theta_x"] + v5["theta_y"] + v5["theta_z"])
        if omega_rad_s == 0.0:
            return linear
        a = self.a_pose(t_ns)
        lever_mm = float(np.linalg.norm(a.origin_mm - self._pivot)) + self._parts.a_outer_radius_mm + 1.0
        return linear + omega_rad_s * lever_mm

    def _clearance_mm(self, t_ns: int) -> float:
        """A lower bound of the distance A can travel (relative to B) before touching it (mm)."""
        a, b = self.a_pose(t_ns), self.b_pose(t_ns)
        rel = b.relative(a)
        # Lowest point of A's (flat, convex-bounded) lower surface is on its outer rim: exact minimum.
        e1z, e2z = rel.rotation[2, 0], rel.rotation[2, 1]
        lowest = rel.origin_mm[2] - self._parts.a_outer_radius_mm * math.hypot(e1z, e2z)
        above_top = lowest - self._parts.b_counterbore_depth_mm
        beside = math.hypot(rel.origin_mm[0], rel.origin_mm[1]) - (
            self._parts.a_outer_radius_mm + self._parts.b_outer_radius_mm
        )
        return max(above_top, beside)

    def _penetration_mm(self, rel: Pose) -> tuple[float, np.ndarray]:
        """Deepest penetration (mm, <= 0: clear) of A's lower surface into B, and where (B frame)."""
        pts = rel.to_world(self._sample_points(rel))  # B's frame
        r = np.hypot(pts[:, 0], pts[:, 1])
        p = self._parts
        surface = np.full(r.shape, -np.inf)
        surface[(r >= p.b_hole_radius_mm) & (r <= p.b_counterbore_radius_mm)] = 0.0
        surface[(r > p.b_counterbore_radius_mm) & (r <= p.b_outer_radius_mm)] = p.b_counterbore_depth_mm
        pen = surface - pts[:, 2]
        k = int(np.argmax(pen))
        return float(pen[k]), pts[k]

    def _sample_points(self, rel: Pose) -> np.ndarray:
        # The rims, plus the exact lowest point of the outer rim (so a flat landing is caught exactly).
        e1z, e2z = rel.rotation[2, 0], rel.rotation[2, 1]
        norm = math.hypot(e1z, e2z)
        if norm < 1e-15:
            return self._rim
        r_out = self._parts.a_outer_radius_mm
        low = np.array([[-r_out * e1z / norm, -r_out * e2z / norm, 0.0]])
        return np.concatenate([self._rim, low])

    def _step_with_contact(self, t0: int, t1: int) -> None:
        """Advance A from t0 to t1; if it would enter B, stop it at contact (it slips on the sucker)."""
        b1 = self.b_pose(t1)
        rel1 = b1.relative(self.a_pose(t1))
        pen1, _ = self._penetration_mm(rel1)
        if pen1 <= 0.0:
            if self._in_contact and pen1 < -CONTACT_RELEASE_MM:
                self._in_contact = False
            return
        rel0 = self.b_pose(t0).relative(self.a_pose(t0))
        # Largest share s of this step's relative travel that stays clear (bisection; at 1 um steps the
        # contact is then located to ~4 nm).
        lo, hi = 0.0, 1.0
        if self._penetration_mm(Pose(rel0.origin_mm, rel1.rotation))[0] > 0.0:
            hi = 0.0
        else:
            for _ in range(8):
                mid = 0.5 * (lo + hi)
                trial = Pose(rel0.origin_mm + mid * (rel1.origin_mm - rel0.origin_mm), rel1.rotation)
                if self._penetration_mm(trial)[0] > 0.0:
                    hi = mid
                else:
                    lo = mid
        s = lo if hi > 0.0 else 0.0
        target = rel0.origin_mm + s * (rel1.origin_mm - rel0.origin_mm)
        self._a_slip_mm = self._a_slip_mm + b1.rotation @ (target - rel1.origin_mm)
        tilted = False
        if not self._in_contact:
            self._in_contact = True
            self.collisions += 1
            self._tilt_on_contact(t1)
            tilted = True
        # Whatever still penetrates (after a tilt, or a start inside contact) is pushed out along B's normal;
        # after a tilt A is also re-seated onto B (it pivoted about the contact, it did not jump off).
        rel = b1.relative(self.a_pose(t1))
        pen, _ = self._penetration_mm(rel)
        if pen > 0.0 or tilted:
            self._a_slip_mm = self._a_slip_mm + b1.normal * pen

    def _check_step(self, stage: SimStage, a_now: np.ndarray, a_goal: np.ndarray, b: Pose,
                    b_top_z: float, offset: np.ndarray) -> None:
        """Refuse (InterlockError "step_too_large") a W4 command that, near contact, travels further than one
        servo period's step: lowering A by more than `interlock_max_step_mm` within `interlock_step_zone_mm`
        of B's counterbore floor, or moving A that far in x-y while A is inside B's counterbore.

        The travel is counted from the higher of where A is and where the last command sends it, so that a
        stage still on its way down cannot be chained into one long plunge."""
        m = self._cfg.machine
        last = self._held_origin(self._w4_vector(stage.target()) + offset)  # where the last command truly sends A

        def gap_mm(point: np.ndarray) -> float:
            return float(np.dot(b.normal, point - b.origin_mm))

        start_gap_mm = min(max(gap_mm(a_now), gap_mm(last)), m.interlock_step_zone_mm)
        descent_mm = start_gap_mm - gap_mm(a_goal)
        if descent_mm > m.interlock_max_step_mm + 1e-9:
            raise InterlockError(
                stage.name, "step_too_large",
                f"lowering A by {descent_mm * 1000:.1f} um in one command within {m.interlock_step_zone_mm * 1000:.0f}"
                f" um of B's floor (limit {m.interlock_max_step_mm * 1000:.0f} um per servo period)",
            )
        if min(a_now[2], a_goal[2]) < b_top_z:
            travel_mm = float(math.hypot(*(a_goal[:2] - a_now[:2])))
            if travel_mm > m.interlock_max_step_mm + 1e-9:
                raise InterlockError(
                    stage.name, "step_too_large",
                    f"moving A {travel_mm * 1000:.1f} um in x-y in one command inside B's counterbore "
                    f"(limit {m.interlock_max_step_mm * 1000:.0f} um per servo period)",
                )

    def _tilt_on_contact(self, t_ns: int) -> None:
        b = self.b_pose(t_ns)
        a = self.a_pose(t_ns)
        rel = b.relative(a)
        _, point = self._penetration_mm(rel)  # clamped at contact: the least clear point is the one that hit
        lever = point - rel.origin_mm
        lever[2] = 0.0
        if np.linalg.norm(lever) < 1e-9:
            lever = np.array([1.0, 0.0, 0.0])
        axis_b = np.cross(lever, np.array([0.0, 0.0, 1.0]))  # rotating about it lifts the contact side
        axis_world = b.rotation @ unit(axis_b)
        self._a_rotation = rot_axis(axis_world, self._cfg.machine.collision_tilt_deg) @ self._a_rotation

    # --- interlock ---
    def w4_guard(self, stage: SimStage, target: Mapping[str, float]) -> None:
        """Refuse (InterlockError "z_before_xy") a W4 move that lowers A to within the clearance above
        B's top surface while A's centre is (now or at the target) more than the tolerance from B's in x-y;
        then (InterlockError "step_too_large") a step near contact longer than one servo period's.
        """
        if not self.a_held():
            return
        m = self._cfg.machine
        self.sync()
        current = self._w4_vector(stage.true_position())
        # A command moves the stage by the target less where it reports itself; A truly goes that far from
        # where it truly is. (Comparing the commanded target with the true position instead would count
        # the stage's own errors, its crosstalk and backlash, as travel: a z-only lift became "x-y travel".)
        offset = current - self._w4_vector(stage.position())
        goal = self._w4_vector(target) + offset
        a_now, a_goal = self._held_origin(current), self._held_origin(goal)
        b = self.b_pose()
        b_top_z = float((b.origin_mm + self._parts.b_counterbore_depth_mm * b.normal)[2])
        lowering_near_b = a_goal[2] < a_now[2] - 1e-9 and a_goal[2] < b_top_z + m.interlock_z_clearance_mm
        off_now = math.hypot(*(a_now[:2] - b.origin_mm[:2]))
        off_goal = math.hypot(*(a_goal[:2] - b.origin_mm[:2]))
        if lowering_near_b and max(off_now, off_goal) > m.interlock_xy_tolerance_mm:
            raise InterlockError(
                stage.name, "z_before_xy",
                f"z target {target['z']:.4f} would bring A within {m.interlock_z_clearance_mm} mm of B's top "
                f"while A is {max(off_now, off_goal) * 1000:.0f} um off B's centre in x-y "
                f"(limit {m.interlock_xy_tolerance_mm * 1000:.0f} um): align x-y first",
            )
        self._check_step(stage, a_now, a_goal, b, b_top_z, offset)
