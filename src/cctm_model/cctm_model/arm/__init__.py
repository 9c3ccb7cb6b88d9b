"""The arm as one object: the model of a single-section arm (single_section.ArmModel), of a
chain of sections (multi_section.MultiSectionArmModel), and pressure sweeps of either (sweep).
Both kinds come from ``ArmModel.from_yaml`` / ``ArmModel.from_dict``."""

from .multi_section import MultiSectionArmModel, SectionTagFit, fit_section_twists
from .single_section import TWIST_COMPONENTS, ArmModel, Equilibrium, Section

__all__ = [
    "TWIST_COMPONENTS",
    "ArmModel",
    "Equilibrium",
    "MultiSectionArmModel",
    "Section",
    "SectionTagFit",
    "fit_section_twists",
]
