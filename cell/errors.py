"""Errors the command line turns into one clear line and exit code 2 (kept light: no heavy imports)."""


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file, the key and the problem."""


class CalibrationStepError(RuntimeError):
    """A calibration step whose scene could not be measured to be trusted; `reason` is a short token."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")
