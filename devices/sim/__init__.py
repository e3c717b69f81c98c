"""The simulated cell: seeded, deterministic physics of parts A and B, stages, cameras, LTMI and glue.

Only the simulator, the runner and the evaluator may import this package (leaves never see truth).
"""

from devices.sim.cell import SimCell
from devices.sim.config import SimConfig
from devices.sim.faults import KNOWN_FAULTS, FaultSpec, parse_fault, parse_faults
from devices.sim.trial import Preparation

__all__ = ["KNOWN_FAULTS", "FaultSpec", "Preparation", "SimCell", "SimConfig", "parse_fault", "parse_faults"]
