"""The simulated cell: seeded, deterministic physics of parts A and B, stages, cameras, LTMI and glue.

Only the simulator, the runner and the evaluator may import this package (leaves never see truth).
"""

from devices.sim.config import SimConfig

__all__ = ["SimConfig"]
