"""Physically consistent synthetic demonstrations (ground truth for tests and samples)."""

from cgi_infer.core.sim.demonstration import (
    SimulatedDemonstration,
    simulate_demonstration,
    simulate_session,
)
from cgi_infer.core.sim.segments import (
    CONSTRAINT_TYPES,
    DOF,
    NoiseModel,
    SimulatedSegment,
    SimulationOptions,
    friction_balance,
    random_direction,
    simulate_segment,
    time_base_ns,
)

__all__ = [
    "CONSTRAINT_TYPES",
    "DOF",
    "NoiseModel",
    "SimulatedDemonstration",
    "SimulatedSegment",
    "SimulationOptions",
    "friction_balance",
    "random_direction",
    "simulate_demonstration",
    "simulate_segment",
    "simulate_session",
    "time_base_ns",
]
from cgi_infer.core.sim.demonstration import *  # noqa: F403  (brief D: demonstrations)
