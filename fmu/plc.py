"""The PLC as an FMI 2.0 co-simulation FMU, `tmm3m_plc.fmu`: the angle law through the safety layer, generated to C
as one step (`controllers.plc.plc_function`), its tables and configuration FMU parameters.

One communication step is one PLC tick: doStep(t, h) runs the tick at t on the readings set at t (each instrument's
value, valid and fresh flags, as `controllers.safety.reading_vector` packs them) and its outputs are that tick's
command, held until the next tick, and the safety layer's flags. Stepped before the plant in each communication
step (a Gauss-Seidel master), the plant is driven over [t, t + h] by the command of tick t, as in the Python loop
(`controllers.loop.ClosedLoop`); a Jacobi master adds one tick of delay, as a PLC that writes its outputs at the end
of its cycle. Start the co-simulation PRESTART_WINDOW_S before 0 with the drum held: the interlock decides at t = 0.

`build_plc(drive)` builds it for an `controllers.AutomationDrive`: the start values of its parameters are the
drive's (its schedule's tables, the safety layer's configuration), the tables' sizes are fixed by it.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from controllers.actuators import Actuator
from controllers.automation import AutomationDrive
from controllers.instruments import SENSORS
from controllers.loop import SETPOINT_ALLOWANCE
from controllers.plc import (LAW_MEMORY, LAW_TABLE_COLUMNS, LAW_TABLE_CONFIG, angle_law_table_function,
                             law_table_config, law_table_sizes, plc_function)
from controllers.redundancy import FIELD_SPECS, MODES
from controllers.safety import (CONFIG_FIELDS, INTERLOCK_RULES, MEMORY_FIELDS, PRESTART_WINDOW_S,
                                READING_INSTRUMENTS, STOP_CHECKS, SUPERVISED, initial_memory, safety_function, supervisor_function)
from dynamics import ccache
from dynamics.drive import RPM_TO_RAD_S
from dynamics.equilibrium import start_state
from dynamics.model import DEFAULT_VARIANT, STATE_NAMES, model_for
from dynamics.parameters import Parameters
from dynamics.simulate import Trajectory
from dynamics.wind import WIND_SPEED_LIMIT_M_S
from ocp.evaluation import ScheduleRun

from .bridge import INSTRUMENT_OUTPUTS
from .builder import Spec, Variable, build, native_source
from .cosim import co_simulate, loop_ticks

__all__ = ["MODEL_IDENTIFIER", "TABLE_PREFIX", "build_plc", "co_simulated_loop", "loop_connections", "plc_spec",
           "reading_names"]

MODEL_IDENTIFIER = "tmm3m_plc"
#: The most readings the logger's mean may be of: a 1-Hz anemometer over the longest window the safety layer takes.
WIND_LOG_SAMPLES_MAX = 600
_UNIT_SUFFIX = {"rad": "rad", "N": "N", "rad/s": "rad_s", "m/s": "m_s"}
#: Units and allowed ranges of the configuration's numbers (as `controllers.SafetyConfig` checks them).
_CONFIG = {
    "lag_s": ("s", 0.0, math.inf, False, False, "how far ahead the table is read: the drive's lag and the "
              "inclinometer's delay"),
    "sample_time_s": ("s", 0.0, 1.0, True, False, "the PLC's tick: the communication step (the washout's step)"),
    "end_centroid_angle_rad": ("rad", -0.5, 0.5, False, False, "the design bridge's end of the lowering"),
    "span_per_drum_rad_rad": ("rad/rad", 0.0, math.inf, True, False, "the span's turn per drum turn near the end"),
    "end_angle_rad": ("rad", -0.5, 0.5, False, False, "horizontal on the design bridge (the landing latch)"),
    "latch_lead_rad_per_rad_s": ("s", 0.0, 1.0, False, False, "the landing latch's read-ahead per drum speed"),
    "encoder_age_s": ("s", 0.0, math.inf, False, False, "the encoder reading's age at most"),
    "drum_start_rad": ("rad", -math.inf, math.inf, False, False, "the drum's angle at the start"),
    "stop_decel_rad_s2": ("rad/s^2", 0.0, math.inf, True, False, "the controlled stop's deceleration"),
    "counts_per_turn": (None, 0.0, math.inf, True, False, "the encoder's counts per drum turn"),
    "tension_max_N": ("N", 0.0, math.inf, True, False, "the tension limit the start is checked against"),
    "rest_pitch_rad": ("rad", -math.inf, math.inf, False, False, "the design bridge's pitch at rest"),
    "tension_uncertainty_N": ("N", 0.0, math.inf, False, False, "the interlock's uncertainty of the mean tension"),
    "wind_uncertainty_m_s": ("m/s", 0.0, math.inf, False, False, "... of the mean wind"),
    "slope_uncertainty_rad": ("rad", 0.0, math.inf, False, False, "... of the mean slope"),
    "head_wind_max_m_s": ("m/s", -math.inf, math.inf, False, True, "the loaded schedule's strongest head wind"),
    "tail_wind_max_m_s": ("m/s", -math.inf, math.inf, False, True, "... strongest tail wind"),
    "slope_min_rad": ("rad", -math.inf, math.inf, False, True, "... lowest slope"),
    "slope_max_rad": ("rad", -math.inf, math.inf, False, True, "... highest slope"),
}
_TABLE_UNITS = {"start_t_s": "s", "start_drum_speed_rad_s": "rad/s", "span_angle_rad": "rad",
                "drum_speed_rad_s": "rad/s", "omega_rad": "rad", "log_gain_rad_s_per_N": None, "washout_rad_s": "rad/s"}
#: The tables' columns that must increase (the interpolation's points), checked at initialisation.
_GRIDS = ("start_t_s", "span_angle_rad", "omega_rad")
#: A table column's FMU parameters are TABLE_PREFIX + column + [k]: apart from the readings' inputs of the same
#: name (drum_speed_rad_s), which structured naming would make one variable (an importer's array and scalar).
TABLE_PREFIX = "table_"


def reading_names() -> dict[str, tuple[str, str, str]]:
    """The PLC's inputs by reading tag (`controllers.safety.READING_INSTRUMENTS`): (value, valid flag, fresh flag).

    Returns
    -------
    dict of str to tuple of str
        E.g. "tension" -> ("load_pin_N", "load_pin_valid", "load_pin_fresh").
    """
    return {tag: (f"{name}_{_UNIT_SUFFIX[SENSORS[name].unit]}", f"{name}_valid", f"{name}_fresh")
            for tag, name in READING_INSTRUMENTS.items()}


def loop_connections(bridge: str = "bridge", plc: str = "plc") -> list[tuple[str, str]]:
    """The closed loop's wiring for `fmu.cosim.co_simulate`: the readings from the bridge, the commands back.

    Each reading comes from the bridge output its instrument reads (`fmu.bridge.INSTRUMENT_OUTPUTS`).

    Parameters
    ----------
    bridge, plc : str
        The instances' names.

    Returns
    -------
    list of (str, str)
        ("source.output", "target.input") pairs.
    """
    wires = [(f"{bridge}.{INSTRUMENT_OUTPUTS[SENSORS[READING_INSTRUMENTS[tag]].signal]}", f"{plc}.{value}")
             for tag, (value, _, _) in reading_names().items()]
    commands = ("drum_speed_command_rad_s", "engine_rpm_command")
    return wires + [(f"{plc}.{name}", f"{bridge}.{name}") for name in commands]


def co_simulated_loop(bridge_fmu: Path, plc_fmu: Path, params: Parameters, actuator: Actuator, horizon_s: float,
                      tick_s: float, signals: dict | None = None,
                      wind_log_m_s: np.ndarray | None = None) -> tuple[ScheduleRun, dict[str, np.ndarray]]:
    """The bridge FMU and the PLC FMU in a loop, and the run as the Python loop's (an `ocp.ScheduleRun`).

    `fmu.cosim.co_simulate` from the pre-start window to horizon_s, the PLC stepped first; the run is made of the
    bridge's states from t = 0.

    Parameters
    ----------
    bridge_fmu, plc_fmu : Path
        The FMUs (`build_bridge`, `build_plc`).
    params : Parameters
        The true bridge (the bridge FMU's parameters).
    actuator : controllers.Actuator
        The drive (the bridge FMU's drive kind).
    horizon_s : float
        The last communication point [s].
    tick_s : float
        The communication step, the PLC's tick [s].
    signals : dict or None
        Inputs set from outside (`co_simulate`), e.g. a reading's valid flag for a dropout.
    wind_log_m_s : ndarray or None
        The anemometer logger's readings before the pre-start window [m/s] (`controllers.loop.log_wind`), the
        PLC's wind_log_mean_m_s and wind_log_samples; None: none.

    Returns
    -------
    tuple of ScheduleRun and dict
        The run from t = 0 (its stop, landing) and the whole record: the bridge's states and the PLC's outputs.
    """
    from .bridge import start_values

    record = {"bridge": list(STATE_NAMES) + ["centroid_angle_rad", "drum_acceleration_rad_s2"],
              "plc": ["drum_speed_command_rad_s", "engine_rpm_command", "landing_tolerance_rad"]
              + [name for name, _, _ in _flags()]}
    logged = np.zeros(0) if wind_log_m_s is None else np.asarray(wind_log_m_s, dtype=float)
    plc = {"wind_log_samples": logged.size, "wind_log_mean_m_s": float(np.mean(logged)) if logged.size else 0.0}
    out = co_simulate({"plc": plc_fmu, "bridge": bridge_fmu}, loop_connections(),
                      loop_ticks(tick_s, PRESTART_WINDOW_S, horizon_s),
                      {"bridge": start_values(params, actuator), "plc": plc}, record, signals)
    after = out["time"] >= 0.0
    states = np.column_stack([out[f"bridge.{name}"][after] for name in STATE_NAMES])
    trajectory = Trajectory(out["time"][after], states, out["bridge.drum_acceleration_rad_s2"][after],
                            {"centroid_angle_rad": out["bridge.centroid_angle_rad"][after]}, params,
                            DEFAULT_VARIANT, None, start_state(model_for(DEFAULT_VARIANT), params))
    return ScheduleRun.of(trajectory), out


def _config_variable(name: str, value: float) -> Variable:
    if name.startswith("no_reading_timeout_"):
        unit, low, high, low_open, infinite, doc = ("s", 0.0, math.inf, True, True, "how long after the start the "
                                                    "instrument may give no valid reading (inf: not needed)")
    elif name in FIELD_SPECS:  # the degraded modes' (controllers.redundancy: the ends RedundancyConfig checks)
        unit, low, high, low_open, infinite, doc = FIELD_SPECS[name]
        unit = None if unit == "-" else unit
    else:
        unit, low, high, low_open, infinite, doc = _CONFIG[name]
    return Variable(name, "Real", "parameter", "fixed", doc, unit, float(value), low, high, low_open, infinite)


def _flags() -> list[tuple[str, str, str]]:
    """(output name, memory entry, description) of the safety layer's flags."""
    flags = [("landed", "landed", "the landing latch: the command is 0 for good"),
             ("tripped", "tripped", "a fault was seen: the controlled stop, then held"),
             ("refused", "refused", "the pre-start interlock refused the start"),
             ("start_decided", "decided", "the interlock has decided (t >= 0)")]
    flags += [(f"fault_{s}_{f}", f"seen_{s}_{f}", f"the fault checks saw {f} on {s}") for s, f in SUPERVISED]
    flags += [(f"interlock_{rule}", f"rule_{rule}", f"the interlock's rule {rule} ({instrument}) refused the start")
              for rule, instrument in INTERLOCK_RULES]
    flags += [(f"mode_{name}", f"mode_{name}", f"the safety layer entered the mode {name} (controllers.redundancy)")
              for name in MODES[1:]]
    flags += [(f"stop_{name}", f"stop_{name}", f"the controlled stop's reason, logged as {what!r} ({instrument})")
              for name, (instrument, what) in STOP_CHECKS.items()]
    return flags


def _on_a_tick(time_s: float, tick_s: float) -> float:
    """The first tick at or after time_s [s] (the PLC takes no other communication step)."""
    return tick_s * math.ceil(time_s / tick_s - 1e-9)


def _c_array(c_type: str, name: str, values: list[str]) -> str:
    """A C array with its size as N_<name> (a define)."""
    return f"#define N_{name} {len(values)}\nstatic const {c_type} {name}[N_{name}] = {{{', '.join(values)}}};"


def plc_spec(drive: AutomationDrive) -> Spec:
    """The PLC FMU of a drive: its variables, the generated step, its FMI 2.0 wrapper.

    Parameters
    ----------
    drive : AutomationDrive
        The drive (schedule, damping gains, drive, instruments, tick): its configuration is the parameters' start.

    Returns
    -------
    Spec
        What `fmu.builder.build` compiles and zips.
    """
    sizes = law_table_sizes(drive.schedule, drive.gains)
    step = plc_function(angle_law_table_function(*sizes), safety_function(), supervisor_function())
    law = law_table_config(drive.schedule, drive.gains, drive.lag_s, drive.sample_time_s)
    safety = dict(zip(CONFIG_FIELDS, drive.safety().vector()))
    parameters = [_config_variable(name, law[name][0]) for name in LAW_TABLE_CONFIG]
    config_names = list(LAW_TABLE_CONFIG)
    for column in (c for group in LAW_TABLE_COLUMNS.values() for c in group if c in law):
        for k, value in enumerate(law[column], start=1):
            parameters.append(Variable(f"{TABLE_PREFIX}{column}[{k}]", "Real", "parameter", "fixed",
                                       f"row {k} of the table column {column} (controllers.plc.LAW_TABLE_COLUMNS)",
                                       _TABLE_UNITS[column], float(value)))
            config_names.append(f"{TABLE_PREFIX}{column}[{k}]")
    parameters += [_config_variable(name, value) for name, value in safety.items()]
    config_names += list(safety)
    ratio = drive.schedule.params.transmission_ratio
    meta = Parameters.__dataclass_fields__["transmission_ratio"].metadata
    parameters.append(Variable("design_transmission_ratio", "Real", "parameter", "fixed", "the design bridge's "
                               "engine-to-drum ratio: the drum-speed command as engine rpm", None, ratio, meta["low"],
                               meta["high"], meta["low_open"]))
    parameters.append(Variable("engine_rpm_max", "Real", "parameter", "fixed", "the engine-rpm command's limiter: "
                               "engine_rpm_command never above it by more than its round-off allowance "
                               "(controllers.ClosedLoop.engine_rpm_max, SETPOINT_ALLOWANCE)", "rpm",
                               drive.limits.engine_rpm_max, 0.0, math.inf, True, True))
    parameters += [Variable("wind_log_mean_m_s", "Real", "parameter", "fixed", "the mean of the anemometer "
                            "logger's readings before the start window (controllers.loop.log_wind): the interlock's "
                            "wind mean sums them with the window's", "m/s", 0.0, -WIND_SPEED_LIMIT_M_S,
                            WIND_SPEED_LIMIT_M_S),
                   Variable("wind_log_samples", "Integer", "parameter", "fixed", "how many readings the logger's "
                            "mean is of (0: the window's mean alone)", None, 0, 0, WIND_LOG_SAMPLES_MAX)]
    inputs = []
    for tag, (value, valid, fresh) in reading_names().items():
        instrument = READING_INSTRUMENTS[tag]
        inputs += [Variable(value, "Real", "input", "continuous", f"the {instrument}'s reading",
                            SENSORS[instrument].unit, 0.0),
                   Variable(valid, "Boolean", "input", "discrete", f"the {instrument} delivers (a reading there is)",
                            start=True),
                   Variable(fresh, "Boolean", "input", "discrete", f"the {instrument}'s reading is a new sample",
                            start=True)]
    flags = _flags()
    outputs = [Variable("drum_speed_command_rad_s", "Real", "output", "discrete", "the command to the drive, at the "
                        "drum, of the last tick", "rad/s"),
               Variable("engine_rpm_command", "Real", "output", "discrete", "the same as engine rpm through "
                        "design_transmission_ratio, limited at engine_rpm_max (the engine path's command)", "rpm"),
               Variable("landing_tolerance_rad", "Real", "output", "discrete", "the landing tolerance the span angle "
                        "supports: the nominal until a span-inclinometer loss latches a wider one", "rad")]
    outputs += [Variable(name, "Boolean", "output", "discrete", doc) for name, _, doc in flags]
    memory = np.concatenate([np.zeros(len(LAW_MEMORY)), initial_memory()])  # the law's, then the safety layer's
    vr = {v.name: f"VR_{v.c_name}" for v in parameters + inputs + outputs}
    grids = [g for g in _GRIDS if g in law]
    readings = list(reading_names().values())
    tables = "\n".join([
        "/* tmm3m_plc_tables.h: generated by fmu.plc: where each entry of the step's config and memory is. */",
        _c_array("int", "CONFIG_VR", [vr[n] for n in config_names]),
        _c_array("double", "MEMORY_START", ["NAN" if math.isnan(v) else repr(float(v)) for v in memory]),
        _c_array("int", "FLAG_VR", [vr[n] for n, _, _ in flags]),
        _c_array("int", "FLAG_MEMORY", [str(len(LAW_MEMORY) + MEMORY_FIELDS.index(m)) for _, m, _ in flags]),
        _c_array("int", "TOLERANCE_MEMORY", [str(len(LAW_MEMORY) + MEMORY_FIELDS.index("landing_tolerance_rad"))]),
        _c_array("int", "WIND_LOG_MEMORY", [str(len(LAW_MEMORY) + MEMORY_FIELDS.index(m)) for m in ("sum_wind",
                                                                                                "n_wind")]),
        *(_c_array("int", f"{kind}_VR", [vr[names[i]] for names in readings])
          for i, kind in enumerate(("READING", "VALID", "FRESH"))),
        _c_array("int", "GRID_FIRST", [vr[f"{TABLE_PREFIX}{g}[1]"] for g in grids]),
        _c_array("int", "GRID_ROWS", [str(law[g].size) for g in grids]),
        _c_array("char *const", "GRID_NAME", [f'"{TABLE_PREFIX}{g}"' for g in grids]), ""])
    defines = {"PLC_STEP": step.name(), "SZ_ARG": max(step.sz_arg(), 4), "SZ_RES": max(step.sz_res(), 1),
               "WORK_IW": max(step.sz_iw(), 1), "WORK_W": max(step.sz_w(), 1), "RPM_TO_RAD_S": RPM_TO_RAD_S,
               "SETPOINT_ALLOWANCE": SETPOINT_ALLOWANCE}
    return Spec(MODEL_IDENTIFIER, "TMM-3M span lowering: the PLC's angle law through its safety layer (tmm3m-lowering)",
                tuple(parameters + inputs + outputs),
                sources={f"{MODEL_IDENTIFIER}.c": native_source(f"{MODEL_IDENTIFIER}.c"),
                         f"{MODEL_IDENTIFIER}_step.c": ccache.casadi_source(f"{MODEL_IDENTIFIER}_step", [step])},
                headers={"fmi2_shell.c": native_source("fmi2_shell.c"), f"{MODEL_IDENTIFIER}_tables.h": tables},
                defines=defines, step_size_s=drive.sample_time_s,
                stop_time_s=_on_a_tick(drive.horizon_s, drive.sample_time_s),
                start_time_s=-PRESTART_WINDOW_S, variable_step=False, interpolates_inputs=False)


def build_plc(drive: AutomationDrive, out: Path) -> Path:
    """Build tmm3m_plc.fmu for a drive into a folder.

    Parameters
    ----------
    drive : AutomationDrive
        The drive (its schedule, gains, instruments and tick: the parameters' start values).
    out : Path
        The folder.

    Returns
    -------
    Path
        The FMU.

    Raises
    ------
    dynamics.errors.SimulationError
        If no C compiler is found (and nothing is cached) or the compile fails.
    """
    return build(plc_spec(drive), out)
