"""Physics of the simulated rig: parameters, state-space models, exact stepping, exact FRFs."""

from sim_hw.model.exact import exact_frf, exact_frfs
from sim_hw.model.linear import INPUTS, OUTPUTS, PhysicalSetup, build_model
from sim_hw.model.params import PilotParams, RigPhysics, Subject
from sim_hw.model.plant import DiscretePlant

__all__ = [
    "INPUTS",
    "OUTPUTS",
    "DiscretePlant",
    "PhysicalSetup",
    "PilotParams",
    "RigPhysics",
    "Subject",
    "build_model",
    "exact_frf",
    "exact_frfs",
]
