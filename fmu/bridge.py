"""The bridge as an FMI 2.0 co-simulation FMU, `tmm3m_bridge.fmu`: the project's model and DOP853 in C.

Its parameters are every `dynamics.Parameters` field (unit, range, `DEFAULT` as start; the steady wind
`wind_speed_m_s` is an input instead, the wind at the span), the drive's kind and figures, and the tension limit
of the over-tension flag. Its inputs are the drum-speed command, the engine-rpm command and the wind; its outputs
the instruments' true signals and the limit flags; the states and the model's outputs are local variables.
`build_bridge` writes it; docs/virtual_commissioning.md lists the variables.

The drive (`DRIVE_KINDS`, parameter ``drive_kind``) means what it means in the project's runs:

- 0 drum speed: the drum at drum_speed_command_rad_s, as a `SpeedTable` (the paper's constant speed): set to the
  command at each communication point, accelerated over the step by the command's derivative when the importer
  gives it (fmi2SetRealInputDerivatives: a piecewise-linear command, kinks on communication points, is followed
  exactly), else held (a staircase).
- 1 engine rpm: the same through the transmission ratio, as `ConstantRpm` and `ocp.EngineRpmSchedule`.
- 2 engine lag, 3 hydraulic lag: `controllers.ENGINE` on engine_rpm_command, `controllers.HYDRAULIC` on
  drum_speed_command_rad_s: the closed loop's drive (`Actuator.plant_rad_s2`, the holding brake included), the
  acceleration computed at each communication point and held over the step, as the loop holds it over its tick.
"""
from __future__ import annotations

from dataclasses import fields
from importlib import resources
from pathlib import Path

import casadi as ca

from controllers.actuators import BRAKE_ENGAGE_RAD_S, ENGINE, ENGINE_RATED_RPM, HYDRAULIC, Actuator
from dynamics import ccache, dop853
from dynamics.drive import RPM_TO_RAD_S, drum_speed_from_engine_rpm
from dynamics.equilibrium import CHASSIS_BALANCE, START_ABSTOL, START_PRESTRETCH_GUESS_M, start_residual
from dynamics.model import DEFAULT_VARIANT, N_STATE, PARAMETER_NAMES, STATE_INDEX, STATE_NAMES, model_for
from dynamics.parameters import DEFAULT, Parameters
from dynamics.simulate import Tolerances
from ocp.limits import Limits

from .builder import Spec, Variable, build, native_source

__all__ = ["DRIVE_KINDS", "INSTRUMENT_OUTPUTS", "MODEL_IDENTIFIER", "PAPER_ENGINE_RPM", "bridge_spec", "build_bridge",
           "start_values"]

MODEL_IDENTIFIER = "tmm3m_bridge"
#: The paper's constant engine speed (section 2.2.4): the inputs' start values, so the FMU alone lowers as the paper.
PAPER_ENGINE_RPM = 1400.0
#: drive_kind: code -> (C name, what it means).
DRIVE_KINDS: dict[int, tuple[str, str]] = {
    0: ("DRIVE_DRUM_SPEED", "the drum at drum_speed_command_rad_s (dynamics.SpeedTable)"),
    1: ("DRIVE_ENGINE_RPM", "the drum at engine_rpm_command through transmission_ratio (dynamics.ConstantRpm)"),
    2: ("DRIVE_ENGINE_LAG", "engine_rpm_command through the engine's lag and ramp limit (controllers.ENGINE)"),
    3: ("DRIVE_HYDRAULIC_LAG", "drum_speed_command_rad_s through the hydraulic drive's lag and limit "
                               "(controllers.HYDRAULIC)"),
}
_OUTPUTS = {  # name -> (unit, description)
    "span_angle_rad": ("rad", "the span's centroid line above its end angle end_centroid_angle_rad (0 at the end: "
                              "the simulator's SPAN_HORIZONTAL); the span inclinometer's true signal less the end"),
    "chassis_pitch_rad": ("rad", "the chassis pitch against gravity (the model's pitch plus slope_rad): the chassis "
                                 "level's true signal"),
    "cable_tension_N": ("N", "the cable tension (the unilateral cable's smooth max(0, T)): the load pin's"),
    "drum_angle_rad": ("rad", "the drum angle: the encoder's true signal"),
    "drum_speed_rad_s": ("rad/s", "the drum speed"),
    "engine_rpm": ("rpm", "the engine speed, the drum speed through transmission_ratio: the tachometer's"),
    "span_hinge_angle_rad": ("rad", "the span's angle at its hinge, omega (the hinge encoder's)"),
    "centroid_angle_rad": ("rad", "the span's centroid line above horizontal, phi + omega - gamma1 - gamma5: the span "
                                  "inclinometer's true signal"),
    "span_wind_m_s": ("m/s", "the wind at the span over the last step (the wind input's mean over it): the "
                             "anemometer's true signal"),
}
#: The output that carries each signal an instrument reads (`controllers.Sensor.signal`): what to connect to a PLC.
INSTRUMENT_OUTPUTS = {"centroid_angle_rad": "centroid_angle_rad", "tension_N": "cable_tension_N",
                      "drum_speed_rad_s": "drum_speed_rad_s", "drum_angle_rad": "drum_angle_rad",
                      "omega_rad": "span_hinge_angle_rad", "wind_speed_m_s": "span_wind_m_s",
                      "chassis_pitch_rad": "chassis_pitch_rad", "engine_rpm": "engine_rpm"}
_FLAGS = {
    "cable_slack": "the cable would be in compression (tension_linear_N < 0): slack for a real cable",
    "cable_over_tension": "cable_tension_N above tension_max_N",
    "span_horizontal": "the span has reached its end (span_angle_rad crossed 0) at least once",
}


def start_values(params: Parameters, actuator: Actuator | None = None) -> dict[str, float]:
    """The bridge FMU's start values for a bridge and a drive.

    Every `Parameters` field (the wind as the wind input), and for an actuator its drive kind (engine or hydraulic
    lag) with its lag and limit.

    Parameters
    ----------
    params : Parameters
        The bridge.
    actuator : controllers.Actuator or None
        The drive; None: the ideal drum-speed drive (drive_kind 0).

    Returns
    -------
    dict of str to float
        Variable name to value, for `fmpy.simulate_fmu(start_values=...)` or `fmu.cosim.co_simulate`.
    """
    values = {**params.to_dict(), "drive_kind": 0}
    if actuator is not None:
        if actuator.engine_path:
            values.update(drive_kind=2, engine_time_constant_s=actuator.time_constant_s,
                          engine_rpm_rate_max=actuator.engine_rpm_rate_max)
        else:
            values.update(drive_kind=3, hydraulic_time_constant_s=actuator.time_constant_s,
                          hydraulic_drum_accel_max_rad_s2=actuator.drum_accel_max_rad_s2)
    return values


def _parameter_variables() -> list[Variable]:
    out = []
    for f in fields(Parameters):
        meta = f.metadata
        wind = f.name == "wind_speed_m_s"
        out.append(Variable(
            f.name, "Real", "input" if wind else "parameter", "continuous" if wind else "fixed",
            meta["doc"] + ("; an input: the wind at the span, held over each step at its mean" if wind else ""),
            None if meta["unit"] == "-" else meta["unit"], getattr(DEFAULT, f.name), meta["low"], meta["high"],
            meta["low_open"]))
    return out


def _drive_variables() -> list[Variable]:
    positive = dict(low=0.0, low_open=True)
    kinds = "; ".join(f"{code}: {meaning}" for code, (_, meaning) in DRIVE_KINDS.items())
    return [
        Variable("drive_kind", "Integer", "parameter", "fixed", f"the drive: {kinds}", None, 0, 0, max(DRIVE_KINDS)),
        Variable("engine_time_constant_s", "Real", "parameter", "fixed", "the engine path's lag (controllers.ENGINE: "
                 + ENGINE.description + ")", "s", ENGINE.time_constant_s, **positive),
        Variable("engine_rpm_rate_max", "Real", "parameter", "fixed", "the engine path's ramp limit (controllers."
                 "ENGINE)", "rpm/s", ENGINE.engine_rpm_rate_max, **positive),
        Variable("hydraulic_time_constant_s", "Real", "parameter", "fixed", "the hydraulic drive's lag (controllers."
                 "HYDRAULIC: " + HYDRAULIC.description + ")", "s", HYDRAULIC.time_constant_s, **positive),
        Variable("hydraulic_drum_accel_max_rad_s2", "Real", "parameter", "fixed", "the hydraulic drive's drum "
                 "acceleration limit (controllers.HYDRAULIC)", "rad/s^2", HYDRAULIC.drum_accel_max_rad_s2, **positive),
        Variable("engine_rated_rpm", "Real", "parameter", "fixed", "the top speed of both lagged drives, the "
                 "YaMZ-238's rated speed (controllers.actuators.ENGINE_RATED_RPM)", "rpm", ENGINE_RATED_RPM,
                 **positive),
        Variable("brake_engage_rad_s", "Real", "parameter", "fixed", "a lagged drive commanded to 0 below this drum "
                 "speed sets its holding brake (controllers.actuators.BRAKE_ENGAGE_RAD_S)", "rad/s",
                 BRAKE_ENGAGE_RAD_S, 0.0),
        Variable("tension_max_N", "Real", "parameter", "fixed", "the tension of the over-tension flag (ocp.Limits: "
                 "allowable cable tension, paper section 2.2.5)", "N", Limits().tension_max_N, **positive),
    ]


_UNITS = (("_rad_s2", "rad/s^2"), ("_rad_s", "rad/s"), ("_m_s", "m/s"), ("_Nm", "N*m"), ("_rad", "rad"),
          ("_N", "N"), ("_m", "m"), ("_W", "W"))


def _unit(name: str) -> str:
    """The unit a state's or an output's name ends with."""
    return next(unit for suffix, unit in _UNITS if name.endswith(suffix))


def _local_names() -> tuple[list[str], list[str]]:
    """The states and the model's outputs that are local variables (those not already an output)."""
    m = model_for(DEFAULT_VARIANT)
    states = [s for s in STATE_NAMES if s not in _OUTPUTS]
    return states, [o for o in m.output_names if o != "tension_N" and o not in _OUTPUTS]


def _variables() -> tuple[Variable, ...]:
    drum_speed = float(drum_speed_from_engine_rpm(PAPER_ENGINE_RPM, DEFAULT))
    inputs = [
        Variable("drum_speed_command_rad_s", "Real", "input", "continuous", "the drum-speed command (drive_kind 0 "
                 "and 3); start: the paper's 1400 rpm on the DEFAULT bridge", "rad/s", drum_speed),
        Variable("engine_rpm_command", "Real", "input", "continuous", "the engine-rpm command (drive_kind 1 and 2); "
                 "start: the paper's 1400 rpm", "rpm", PAPER_ENGINE_RPM),
    ]
    outputs = [Variable(name, "Real", "output", "continuous", doc, unit) for name, (unit, doc) in _OUTPUTS.items()]
    outputs += [Variable("drum_acceleration_rad_s2", "Real", "output", "continuous",
                         "the drum acceleration the drive applied over the last step", "rad/s^2"),
                Variable("span_horizontal_time_s", "Real", "output", "discrete", "when the span first reached its "
                         "end, located on the integrator's dense output (-1 before)", "s")]
    outputs += [Variable(name, "Boolean", "output", "discrete", doc) for name, doc in _FLAGS.items()]
    states, model_outputs = _local_names()
    locals_ = [Variable(s, "Real", "local", "continuous", f"state {s} (dynamics.STATE_NAMES)", _unit(s))
               for s in states]
    locals_ += [Variable(o, "Real", "local", "continuous", f"model output {o} (LoweringModel.output_names)", _unit(o))
                for o in model_outputs]
    prestretch = Variable("prestretch_m", "Real", "calculatedParameter", "fixed", "the cable's pre-stretch of the "
                          "static start (dynamics.StartState.prestretch_m)", "m")
    return tuple(_parameter_variables() + inputs + _drive_variables() + outputs + [prestretch] + locals_)


def _functions() -> tuple[list[ca.Function], list[str]]:
    """The CasADi functions of the FMU's model C and the Real variables its signals function writes, in order."""
    variant = DEFAULT_VARIANT
    m = model_for(variant)
    rhs, outputs, parametric = dop853.model_functions(variant, False)
    z = ca.SX.sym("z", 4)
    g = start_residual(m)(z, m.p_sym)
    start = ca.Function(f"{MODEL_IDENTIFIER}_start", [z, m.p_sym], [g, ca.densify(ca.jacobian(g, z))])
    x, u, p = m.x_sym, m.u_sym, m.p_sym
    named = m.output_expressions(x, u, p)
    end = m.end_function(x, p)
    span_end = ca.Function(f"{MODEL_IDENTIFIER}_span_end", [p], [ca.densify(ca.vertcat(
        ca.jacobian(end, x).T, ca.substitute(end, x, ca.DM.zeros(N_STATE))))])
    if ca.depends_on(ca.jacobian(end, x), x):
        raise ValueError("the span's end is not affine in the state: the FMU watches it as an affine event")
    slope, ratio = p[PARAMETER_NAMES.index("slope_rad")], p[PARAMETER_NAMES.index("transmission_ratio")]
    speed = x[STATE_INDEX["drum_speed_rad_s"]]
    signals = {"span_angle_rad": end, "chassis_pitch_rad": x[STATE_INDEX["phi_rad"]] + slope,
               "cable_tension_N": named["tension_N"], "drum_angle_rad": x[STATE_INDEX["drum_angle_rad"]],
               "drum_speed_rad_s": speed, "engine_rpm": speed * ratio / RPM_TO_RAD_S,
               "span_hinge_angle_rad": x[STATE_INDEX["omega_rad"]], "centroid_angle_rad": named["centroid_angle_rad"],
               "span_wind_m_s": p[PARAMETER_NAMES.index("wind_speed_m_s")]}
    states, model_outputs = _local_names()
    signals.update({s: x[STATE_INDEX[s]] for s in states})
    signals.update({o: named[o] for o in model_outputs})
    signal_function = ca.Function(f"{MODEL_IDENTIFIER}_signals", [x, u, p],
                                  [ca.densify(ca.cse(ca.vertcat(*signals.values())))])
    return [rhs, outputs, parametric, start, signal_function, span_end], list(signals)


def bridge_spec() -> Spec:
    """The bridge FMU's variables, generated model C, the DOP853 driver and its FMI 2.0 wrapper.

    Returns
    -------
    Spec
        What `fmu.builder.build` compiles and zips.
    """
    functions, signal_names = _functions()
    rhs, outputs, parametric, start, signals, span_end = functions
    states = {name: STATE_INDEX[name] for name in ("q_m", "y_m", "phi_rad", "omega_rad", "drum_angle_rad",
                                                   "drum_speed_rad_s")}
    x_names = {"q_m": "X_Q", "y_m": "X_Y", "phi_rad": "X_PHI", "omega_rad": "X_OMEGA",
               "drum_angle_rad": "X_DRUM_ANGLE", "drum_speed_rad_s": "X_DRUM_SPEED"}
    tolerances = Tolerances()
    defines = {"N_STATE": N_STATE, "N_PARAMETERS": len(PARAMETER_NAMES), "N_P": len(PARAMETER_NAMES) + 1,
               "N_EXTENDED": len(PARAMETER_NAMES) + 1 + parametric.nnz_out(0), "N_MODEL_OUTPUTS": outputs.nnz_out(0),
               "N_SIGNALS": len(signal_names), "PARAMETER_WIND": PARAMETER_NAMES.index("wind_speed_m_s"),
               "WORK_IW": max(max(f.sz_iw() for f in functions), 1), "WORK_W": max(max(f.sz_w() for f in functions), 1),
               "RTOL": tolerances.rtol, "ATOL": tolerances.atol, "MAX_STEPS": dop853.MAX_STEPS,
               "START_PRESTRETCH_GUESS": START_PRESTRETCH_GUESS_M, "START_ABSTOL": START_ABSTOL,
               "CHASSIS_BALANCE": CHASSIS_BALANCE,
               "CONSISTENT_CABLE": int(DEFAULT_VARIANT.cable == "consistent"),
               "MODEL_RHS": rhs.name(), "MODEL_OUTPUTS": outputs.name(), "MODEL_PARAMETRIC": parametric.name(),
               "MODEL_START": start.name(), "MODEL_SIGNALS": signals.name(), "MODEL_SPAN_END": span_end.name(),
               **{x_names[name]: index for name, index in states.items()},
               **{c_name: code for code, (c_name, _) in DRIVE_KINDS.items()}}
    tables = ("/* tmm3m_bridge_signals.h: generated by fmu.bridge: which variable each entry of the signals function "
              "and of the parameter vector is. */\n"
              f"static const int SIGNAL_VR[N_SIGNALS] = {{{', '.join(f'VR_{n}' for n in signal_names)}}};\n"
              f"static const int PARAMETER_VR[N_PARAMETERS] = {{{', '.join(f'VR_{n}' for n in PARAMETER_NAMES)}}};\n")
    model_c = f"{MODEL_IDENTIFIER}_model.c"
    return Spec(MODEL_IDENTIFIER, "TMM-3M span lowering by its cable winch: 4-DOF multibody model, DOP853 in C "
                "(tmm3m-lowering)", _variables(),
                sources={f"{MODEL_IDENTIFIER}.c": native_source(f"{MODEL_IDENTIFIER}.c"),
                         model_c: ccache.casadi_source(f"{MODEL_IDENTIFIER}_model", functions)},
                headers={"fmi2_shell.c": native_source("fmi2_shell.c"),
                         "dop853.c": (resources.files("dynamics") / "native" / "dop853.c").read_text(),
                         f"{MODEL_IDENTIFIER}_signals.h": tables},
                defines=defines, step_size_s=0.01, stop_time_s=80.0)


def build_bridge(out: Path) -> Path:
    """Build tmm3m_bridge.fmu into a folder.

    Parameters
    ----------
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
    return build(bridge_spec(), out)
