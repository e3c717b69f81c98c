"""The control-period steps of the three servos (controllers I, II, III of the paper)."""

from __future__ import annotations

import numpy as np

from behaviors.controllers import clamp_norm
from behaviors.planning import centre_error_um
from behaviors.servo import Servo, ServoStep


class AttitudeStep(ServoStep):
    """Controller I (eq 20): B's attitude error (deg) in, W5 theta_x, theta_y out."""

    def __init__(self, name: str, servo: Servo) -> None:
        super().__init__(name, servo, reads=("b/attitude_deg", "attitude/target_deg"),
                         writes=("attitude/error_deg",))

    def error(self) -> np.ndarray:
        error = np.asarray(self.get("b/attitude_deg")) - np.asarray(self.get("attitude/target_deg"))
        self.set("attitude/error_deg", (float(error[0]), float(error[1])))
        return error

    def apply(self, delta_u: np.ndarray) -> np.ndarray:
        step = clamp_norm(-delta_u, self.servo.params.max_step)
        w5 = self.ctx.devices.w5
        target = w5.target()
        goal = {"theta_x": target["theta_x"] + float(step[0]), "theta_y": target["theta_y"] + float(step[1])}
        self.command("w5", "move_to", **goal)
        w5.move_to(goal)
        return step

    def stage_moving(self) -> bool:
        return self.ctx.devices.w5.is_moving()


class CentreStep(ServoStep):
    """Controller II (eq 21): top-view centre error of A against B (um) in, W4 x, y out.

    The error is taken against where A's upper inner circle must appear when A sits coaxially in B at
    the glue gap (B is tilted like A after Stage I), not against B's hole centre itself.
    """

    def __init__(self, name: str, servo: Servo) -> None:
        super().__init__(name, servo, reads=("a/center_px", "b/center_px", "a/normal"), writes=("centre/error_um",))

    def error(self) -> np.ndarray:
        error = centre_error_um(self)
        self.set("centre/error_um", (float(error[0]), float(error[1])))
        return error

    def apply(self, delta_u: np.ndarray) -> np.ndarray:
        step_um = clamp_norm(-delta_u, self.servo.params.max_step)
        w4 = self.ctx.devices.w4
        target = w4.target()
        goal = {"x": target["x"] + float(step_um[0]) / 1000.0, "y": target["y"] + float(step_um[1]) / 1000.0}
        self.command("w4", "move_to", **goal)
        w4.move_to(goal)
        return step_um

    def stage_moving(self) -> bool:
        return self.ctx.devices.w4.is_moving()


class DepthStep(ServoStep):
    """Controller III (eq 22): A's upper-surface height error (um) from the LTMI in, W4 z out.

    Never commands a step that, by the last reading, would leave a gap smaller than `min_gap_um`
    (no overshoot into contact).
    """

    def __init__(self, name: str, servo: Servo) -> None:
        super().__init__(name, servo, reads=("depth/a_point", "depth/target_z_mm"), writes=("depth/error_um",))

    def error(self) -> np.ndarray:
        z_mm = self.get("depth/a_point")[2]
        error_um = (z_mm - self.get("depth/target_z_mm")) * 1000.0
        self.set("depth/error_um", float(error_um))
        return np.asarray([error_um])

    def apply(self, delta_u: np.ndarray) -> np.ndarray:
        process = self.ctx.process
        step_um = float(np.clip(-delta_u[0], -self.servo.params.max_step, self.servo.params.max_step))
        error_um = self.servo.last_error[0]
        lowest_step_um = -(error_um + process.glue_gap_um - process.min_gap_um)
        step_um = max(step_um, lowest_step_um)
        w4 = self.ctx.devices.w4
        goal = {"z": w4.target()["z"] + step_um / 1000.0}
        self.command("w4", "move_to", **goal)
        w4.move_to(goal)
        return np.asarray([step_um])

    def stage_moving(self) -> bool:
        return self.ctx.devices.w4.is_moving()
