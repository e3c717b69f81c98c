"""The simulated cell: all devices on one seeded world, with faults applied at their times."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from devices.clock import Clock
from devices.protocols import CellDevices
from devices.sim.cameras import SimCamera
from devices.sim.config import SimConfig
from devices.sim.disturbance import FrameDisturbance
from devices.sim.error_budget import ERROR_SOURCES, ErrorSource
from devices.sim.faults import FaultSpec, parse_faults
from devices.sim.geometry import Pose
from devices.sim.glue import Glue, SimUvLamp, SimVacuum, draw_glue
from devices.sim.imaging import ImagingTrial, draw_imaging
from devices.sim.ltmi import SimLtmi
from devices.sim.part_tolerances import AsMadeParts, draw_parts
from devices.sim.render import NoiseBank
from devices.sim.side_edge import draw_side_edge
from devices.sim.side_focus import SideFocus
from devices.sim.stages import SimStage
from devices.sim.trial import Preparation, Trial, draw_trial, preparation
from devices.sim.truth import assembly_truth, state_truth
from devices.sim.vibration import Vibration
from devices.sim.views import SideView, TopView
from devices.sim.world import World

# Child generators of the trial seed, spawned in this fixed order (append new ones at the end only, so
# that existing streams, and thus existing trials, stay as they are).
_STREAMS = ("trial", "stain_fault", "w1", "w4", "w5", "c1", "c2", "c3", "ltmi", "glue", "noise_bank",
            *(f"errors_{source}" for source in ERROR_SOURCES), "w2", "w3")


class SimCell:
    """A simulated assembly cell, deterministic for (config, seed, faults, the sequence of calls).

    Args:
        config: the cell's physics.
        seed: the trial seed (part poses, B's offset, stains, LTMI bias, noise).
        clock: the run's clock (the runner advances it; devices only read it).
        faults: fault specs `name[@time_s][:device]` or FaultSpec (see devices.sim.faults).

    Attributes:
        devices: the devices, as the tree sees them.
        nominal: what the operator knows of the preparation (not truth).
    """

    def __init__(self, config: SimConfig, seed: int, clock: Clock,
                 faults: Sequence[str | FaultSpec] = ()) -> None:
        self.config, self.seed, self.clock = config, seed, clock
        self.faults = parse_faults(faults)
        root = np.random.Generator(np.random.PCG64(seed))
        rng = dict(zip(_STREAMS, root.spawn(len(_STREAMS)), strict=True))
        # The paper world's sources: each draws its per-trial values from its own stream (devices.sim.error_budget).
        self.error_rng: dict[ErrorSource, np.random.Generator] = {
            source: rng[f"errors_{source}"] for source in ERROR_SOURCES}
        forced_stains = any(f.name == "stain" for f in self.faults)
        self.trial: Trial = draw_trial(config, rng["trial"], rng["stain_fault"], forced_stains)
        self.nominal: Preparation = preparation(config, self.trial)

        def sync() -> None:
            self.world.sync()

        nominal = self.nominal
        self.w1 = SimStage("w1", config.w1.axes(), nominal.w1_start, clock, rng["w1"], before_command=sync,
                           motion=config.error_table("motion") if config.source_scale("motion") else None,
                           motion_rng=self.error_rng["motion"])
        self.w4 = SimStage("w4", config.w4.axes(), nominal.w4_start, clock, rng["w4"], before_command=sync,
                           motion=config.error_table("motion") if config.source_scale("motion") else None,
                           motion_rng=self.error_rng["motion"], drifts=True)
        self.w5 = SimStage("w5", config.w5.axes(), nominal.w5_start, clock, rng["w5"], before_command=sync,
                           motion=config.error_table("motion") if config.source_scale("motion") else None,
                           motion_rng=self.error_rng["motion"])
        self.as_made: AsMadeParts = draw_parts(config.parts, config.error_table("parts"), self.error_rng["parts"],
                                               config.source_scale("parts"))
        self.world = World(config, self.trial, self.w4, self.w5, clock, self.as_made)
        self.w4.add_guard(self.world.w4_guard)
        # The paper world's vibration and glue (their own streams; the ideal ones when off).
        self.world.vibration = Vibration(config.error_table("vibration"), self.error_rng["vibration"])
        self.glue = Glue(config.glue, self.world, draw_glue(config.error_table("glue"), self.error_rng["glue"]))
        self.uv = SimUvLamp(self.glue, self.world, clock)
        self.vacuum = SimVacuum(config.glue, self.glue, self.world, rng["glue"])
        self.ltmi = SimLtmi(config.ltmi, clock, rng["ltmi"], self.trial.ltmi_bias_um, self.w1, self.world,
                            self.trial.stains, errors=SimLtmi.paper_errors(config, self.error_rng["ltmi"]))
        banks: dict[tuple[int, int], NoiseBank] = {}
        for shape in (config.c1.shape, config.c2.shape, config.c3.shape):
            if shape not in banks:
                banks[shape] = NoiseBank(rng["noise_bank"], shape)  # one bank per frame size, shared
        view_centre = np.asarray(config.placement.b_nominal_floor_center_mm, dtype=float)
        view_centre = view_centre + np.array([0.0, 0.0, config.parts.b_counterbore_depth_mm])
        # C1's imaging errors (paper world; devices.sim.imaging): each stain's level and contrast are
        # self.imaging.stain_levels / stain_contrasts, in the order of self.trial.stains.
        self.imaging: ImagingTrial = draw_imaging(config, self.error_rng["imaging"], self.trial.stains)
        self.ltmi.stain_contrasts = self.imaging.stain_contrasts  # a light stain still returns some light
        self._top = TopView(config.c1, self.as_made.parts, config.stains, banks[config.c1.shape], self.imaging,
                            clock)
        # B's rim as made and the side lenses' defocus (paper world): one B, so both views share the draws.
        side_edge = (draw_side_edge(config.parts.b_outer_radius_mm, config.error_table("side_views"),
                                    self.error_rng["side_views"])
                     if config.source_scale("side_views") > 0.0 else None)
        self._front = SideView(config.c2, "c2", view_centre, self.as_made.parts, banks[config.c2.shape],
                               side_edge, self.as_made)
        self._side = SideView(config.c3, "c3", view_centre, self.as_made.parts, banks[config.c3.shape],
                              side_edge, self.as_made)
        # The focus stages of the front and side views (the paper's W2, W3): CellDevices.extras["w2"], ["w3"].
        self.w2 = SideFocus("w2", "y", config.c2.focus_stage, clock, rng["w2"], lambda: self._autofocus_mm("c2"),
                            before_command=sync)
        self.w3 = SideFocus("w3", "x", config.c3.focus_stage, clock, rng["w3"], lambda: self._autofocus_mm("c3"),
                            before_command=sync)
        cameras = ("c1", "c2", "c3")
        self._disturbance = {name: FrameDisturbance(config.disturbances, rng[name]) for name in cameras}
        self._camera_rng = {name: rng[name] for name in cameras}
        self.c1 = SimCamera("c1", config.c1.shape, config.c1.um_per_px, config.c1.frame_time_s, clock,
                            self._render_c1)
        self.c2 = SimCamera("c2", config.c2.shape, config.c2.um_per_px, config.c2.frame_time_s, clock,
                            lambda: self._render_side("c2"))
        self.c3 = SimCamera("c3", config.c3.shape, config.c3.um_per_px, config.c3.frame_time_s, clock,
                            lambda: self._render_side("c3"))
        self._ball_scene = False
        self._estop_ns: int | None = None
        for fault in self.faults:
            self._apply(fault)
        self.devices = CellDevices(w1=self.w1, w4=self.w4, w5=self.w5, c1=self.c1, c2=self.c2, c3=self.c3,
                                   ltmi=self.ltmi, vacuum=self.vacuum, uv=self.uv,
                                   extras={"w2": self.w2, "w3": self.w3})

    # --- what the runner and the evaluator see ---
    def truth(self) -> dict[str, float | int | bool]:
        """Assembly errors now: center_um, depth_um, gap_um, attitude_deg, collisions, released_uncured,
        bonded, cured, and what the cell could not know (A's true thickness and bow, the LTMI's readings'
        true errors): see devices.sim.truth.assembly_truth."""
        self.world.sync()
        return assembly_truth(self.config, self.world, self.glue, self.ltmi.true_errors())

    def truth_state(self) -> dict[str, float]:
        """Every physical state as plain floats (world mm, unit normals, W positions, dose, flags 0/1)."""
        self.world.sync()
        stages = {"w1": self.w1, "w4": self.w4, "w5": self.w5}
        return state_truth(self.world, self.glue, stages, self.uv, self.vacuum, self.clock.now_ns())

    def ball_centre_mm(self) -> np.ndarray:
        """Truth: the calibration ball's centre now (world mm), W1's true position plus the mount offset."""
        w1 = self.w1.true_position(self.clock.now_ns())
        return np.array([w1["x"], w1["y"], w1["z"]]) + np.asarray(self.config.ball.mount_offset_mm, dtype=float)

    def estop_requested(self, now_ns: int) -> bool:
        """True once an `estop` fault's time has come (the runner polls this every tick)."""
        return self._estop_ns is not None and now_ns >= self._estop_ns

    # --- scenes ---
    def enable_ball_scene(self, on: bool = True) -> None:
        """Switch the telecentric-calibration scene on or off.

        While on, C2 and C3 see only the calibration ball on W1 (config `ball`; B is taken off their views,
        its physics is unchanged); C1 and the LTMI are unaffected.
        """
        self._ball_scene = bool(on)

    @property
    def ball_scene(self) -> bool:
        """True while C2 and C3 see the calibration ball instead of B."""
        return self._ball_scene

    def camera(self, name: str) -> SimCamera:
        """A camera by name ("c1", "c2", "c3")."""
        return {"c1": self.c1, "c2": self.c2, "c3": self.c3}[name]

    def stage(self, name: str) -> SimStage:
        """A stage by name ("w1", "w4", "w5")."""
        return {"w1": self.w1, "w4": self.w4, "w5": self.w5}[name]

    # --- internals ---
    def _render_c1(self) -> np.ndarray:
        self.world.sync()
        now = self.clock.now_ns()
        w1 = self.w1.true_position(now)
        cond = self._disturbance["c1"].draw(now)
        # C1 shakes with W1: the parts as seen from it (their vibration minus W1's) shift in the frame.
        a, b = self.world.seen_poses("w1")
        return self._top.render((w1["x"], w1["y"], w1["z"]), a, b, self.trial.stains, cond,
                                self._camera_rng["c1"], laser=self.ltmi.laser_spot())

    def _render_side(self, name: str) -> np.ndarray:
        self.world.sync()
        now = self.clock.now_ns()
        cond = self._disturbance[name].draw(now)
        view = self._front if name == "c2" else self._side
        camera: Literal["c2", "c3"] = "c2" if name == "c2" else "c3"
        if self._ball_scene:
            ball = self.config.ball
            centre = self.ball_centre_mm()
            if self.world.vibration.on:  # the ball shakes with W1, the camera on its own
                centre = centre + self.world.vibration.relative_mm("w1", camera, now)
            return view.render_ball(centre, ball.radius_mm, ball.level, cond, self._camera_rng[name])
        a, b = self.world.seen_poses(camera)
        sucker = self.world.sucker_pose()
        if self.world.vibration.on:  # the sucker shakes with W4, the camera on its own
            sucker = Pose(sucker.origin_mm + self.world.vibration.relative_mm("w4", camera, now), sucker.rotation)
        focus = (self.w2 if name == "c2" else self.w3).focus_mm(now)
        return view.render(b, cond, self._camera_rng[name], a=a, sucker=sucker, focus_mm=focus)

    def _autofocus_mm(self, name: str) -> float:
        """Where the view's own focusing holds its focal plane now (depth from the views' mid-plane, mm)."""
        self.world.sync()
        camera: Literal["c2", "c3"] = "c2" if name == "c2" else "c3"
        _, b = self.world.seen_poses(camera)
        return (self._front if name == "c2" else self._side).autofocus_mm(b)

    def _apply(self, fault: FaultSpec) -> None:
        t, target = fault.at_ns, fault.target()
        cfg = self.config
        match fault.name:
            case "stain":
                pass  # drawn with the trial
            case "light-change":
                self._disturbance[target or "c1"].add_light_step(t, cfg.disturbances.light_change_step)
            case "vibration":
                for name in (target,) if target else ("c1", "c2", "c3"):
                    self._disturbance[name].add_vibration(t, cfg.disturbances.vibration_fault_duration_s)
            case "ltmi-dropout":
                self.ltmi.schedule_dropout(t)
            case "ltmi-dead":
                self.ltmi.schedule_dead(t)
            case "camera-drop":
                self.camera(target or "c1").schedule_drop(t)
            case "camera-dead":
                self.camera(target or "c1").schedule_dead(t)
            case "stage-timeout":
                self.stage(target or "w4").schedule_timeout(t, cfg.machine.stage_timeout_extra_s)
            case "stage-stall":
                self.stage(target or "w4").schedule_stall(t)
            case "vacuum-loss":
                self.world.schedule(t, self.vacuum.force_release)
            case "uv-failure":
                self.world.schedule(t, self.uv.fail)
            case "estop":
                self._estop_ns = t if self._estop_ns is None else min(self._estop_ns, t)
            case _:
                raise ValueError(f"No way to apply fault {fault.name!r}")
