"""The plant and the PLC as FMI 2.0 co-simulation FMUs, for virtual commissioning in other tools.

`build_bridge` writes tmm3m_bridge.fmu (the model and the project's DOP853 in C), `build_plc` tmm3m_plc.fmu (the
angle law through the safety layer, generated to C); `fmu.builder` is the small generic builder under both
(modelDescription.xml from a list of variables, the system C compiler, the zip with its sources), `fmu.cosim` a
small co-simulation master over FMPy (`co_simulate`, wired by `loop_connections`). docs/virtual_commissioning.md
lists the variables and how each tool loads the FMUs.
"""
from .bridge import DRIVE_KINDS, INSTRUMENT_OUTPUTS, build_bridge
from .builder import Spec, Variable, build
from .cosim import co_simulate, loop_ticks
from .plc import build_plc, loop_connections

__all__ = ["DRIVE_KINDS", "INSTRUMENT_OUTPUTS", "Spec", "Variable", "build", "build_bridge", "build_plc",
           "co_simulate", "loop_connections", "loop_ticks"]
