"""Stage III leaves: cure the glue with UV, then release A and lift the sucker away."""

from __future__ import annotations

from py_trees.common import Status

from behaviors.leaf import CellLeaf


class CureGlue(CellLeaf):
    """UV on until the lamp has delivered `cure_time_s` of dose (s at nominal intensity), then UV off."""

    def initialise(self) -> None:
        super().initialise()
        self._start_dose_s = self.ctx.devices.uv.dose_s()
        self.command("uv", "uv_on")
        self.ctx.devices.uv.uv_on()

    def update(self) -> Status:
        uv = self.ctx.devices.uv
        if not uv.is_on():
            return self.fail("uv_failure", "the UV lamp is off while curing")
        delivered = uv.dose_s() - self._start_dose_s
        self.feedback_message = f"cured {delivered:.1f} / {self.ctx.process.cure_time_s:.1f} s"
        if delivered < self.ctx.process.cure_time_s:
            return Status.RUNNING
        self.command("uv", "uv_off")
        uv.uv_off()
        return Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self.status == Status.RUNNING:
            self.ctx.devices.uv.uv_off()


class CheckCured(CellLeaf):
    """SUCCESS when the UV dose delivered reaches the cure time; no release otherwise."""

    def update(self) -> Status:
        dose = self.ctx.devices.uv.dose_s()
        if dose + 1e-9 < self.ctx.process.cure_time_s:
            return self.fail("not_cured", f"UV dose {dose:.1f} s < {self.ctx.process.cure_time_s:.1f} s")
        return Status.SUCCESS


class ReleaseVacuum(CellLeaf):
    """Switch the vacuum off (the device refuses it before the cure)."""

    def update(self) -> Status:
        self.command("vacuum", "vacuum_off")
        self.ctx.part_released = True  # before the call: the watchdog must not take the release for a loss
        self.ctx.release_w4_z_mm = float(self.ctx.devices.w4.position()["z"])
        try:
            self.ctx.devices.vacuum.vacuum_off()
        except BaseException:
            # Refused (release_before_cure) or failed: A is still held, and a later loss must be seen as one.
            self.ctx.part_released = False
            self.ctx.release_w4_z_mm = None
            raise
        return Status.SUCCESS


class EnsureVacuumOn(CellLeaf):
    """Preparation: A must be held, and the operator's preparation left the vacuum on (paper step 0).

    The suction is never switched on here: once it has dropped, A may have shifted or fallen off the sucker,
    and switching it back on would carry on with a part in an unknown place (or none)."""

    def update(self) -> Status:
        if not self.ctx.devices.vacuum.is_on():
            return self.fail("vacuum_loss", "the vacuum is off: A is not held as the preparation left it")
        return Status.SUCCESS
