"""The arm as one object: what every arm does (base.Arm), the arm of one section
(single_section.ArmModel), a chain of sections (multi_section.MultiSectionArmModel), the
equilibrium a node publishes (equilibrium.ArmEquilibrium) and pressure sweeps (sweep). Both
kinds come from ``ArmModel.from_yaml`` / ``from_dict`` / ``from_spec``."""

from .base import Arm, Section
from .equilibrium import ArmEquilibrium, Equilibrium, EquilibriumTracker, arm_equilibrium
from .multi_section import MultiSectionArmModel, NotForMultiSection
from .single_section import TWIST_COMPONENTS, ArmModel

__all__ = [
    "TWIST_COMPONENTS",
    "Arm",
    "ArmEquilibrium",
    "ArmModel",
    "Equilibrium",
    "EquilibriumTracker",
    "MultiSectionArmModel",
    "NotForMultiSection",
    "Section",
    "arm_equilibrium",
]
