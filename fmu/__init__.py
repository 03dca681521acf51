"""The plant and the PLC as FMI 2.0 co-simulation FMUs, for virtual commissioning in other tools.

`build_bridge` writes tmm3m_bridge.fmu (the model and the project's DOP853 in C); `fmu.builder` is the small
generic builder under it (modelDescription.xml from a list of variables, the system C compiler, the zip with its
sources). docs/virtual_commissioning.md lists the variables and how each tool loads the FMUs.
"""
from .bridge import DRIVE_KINDS, build_bridge
from .builder import Spec, Variable, build

__all__ = ["DRIVE_KINDS", "Spec", "Variable", "build", "build_bridge"]
