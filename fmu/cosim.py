"""A small co-simulation master over FMPy: FMI 2.0 co-simulation FMUs connected output to input, stepped in turn
(Gauss-Seidel: each FMU's inputs are set from the outputs its sources have now, the FMUs in the order given).

`co_simulate` runs them over given communication points and records what is asked; `loop_ticks` gives the points
the Python closed loop ticks at (`controllers.loop.ClosedLoop`: the pre-start window's ticks, then from 0 by sums of
the tick, as `dynamics.dop853.follow_law` steps), so that a PLC FMU sees the same times as the Python PLC.
FMPy is a test dependency: it is imported when a co-simulation runs.
"""
from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["co_simulate", "loop_ticks"]


def loop_ticks(tick_s: float, prestart_s: float, horizon_s: float) -> np.ndarray:
    """The communication points of a closed loop: the pre-start's ticks (k - n)·tick, then 0, 0 + tick, ...

    Parameters
    ----------
    tick_s : float
        The tick [s].
    prestart_s : float
        The pre-start window [s] (the drum held while the interlock reads).
    horizon_s : float
        The last point [s].

    Returns
    -------
    ndarray
        The points [s], increasing.
    """
    n = int(round(prestart_s / tick_s))
    times = [(k - n) * tick_s for k in range(n)]
    t = 0.0
    while t < horizon_s - 1e-12:
        times.append(t)
        t = min(t + tick_s, horizon_s)
    times.append(t)
    return np.array(times)


def _setter(fmu, variable):
    kind = variable.type
    return {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}[kind]


def _getter(fmu, variable):
    return {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}[variable.type]


def co_simulate(fmus: dict[str, Path], connections: list[tuple[str, str]], times: np.ndarray,
                start_values: dict[str, dict[str, float]] | None = None,
                record: dict[str, list[str]] | None = None,
                signals: dict[str, Callable[[float], float]] | None = None) -> dict[str, np.ndarray]:
    """Co-simulate FMUs over communication points, stepping them in the order given.

    Parameters
    ----------
    fmus : dict of str to Path
        Instance name to its .fmu, in stepping order.
    connections : list of (str, str)
        ("source.output", "target.input") pairs, by instance and variable name.
    times : ndarray
        The communication points [s], increasing; the first is the start.
    start_values : dict or None
        Per instance, variable name to its start value (parameters, inputs).
    record : dict or None
        Per instance, the variables to record at every point.
    signals : dict or None
        "instance.input" to a function of the communication point [s]: inputs set from outside (a fault, a test
        signal), before the instance's connected inputs at every point.

    Returns
    -------
    dict of str to ndarray
        "time" and "instance.variable" for each recorded variable, one entry per point.

    Raises
    ------
    Exception
        FMPy's, when an FMU refuses a call (its logger's message says why).
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    instances, variables, folders = {}, {}, []
    try:
        for name, path in fmus.items():
            folders.append(extract(str(path)))
            description = read_model_description(folders[-1])
            fmu = FMU2Slave(guid=description.guid, unzipDirectory=folders[-1],
                            modelIdentifier=description.coSimulation.modelIdentifier, instanceName=name)
            fmu.instantiate()
            instances[name] = fmu
            variables[name] = {v.name: v for v in description.modelVariables}
            fmu.setupExperiment(startTime=float(times[0]))
        wanted, rows = _stepped(instances, variables, connections, times, start_values or {}, record or {},
                                signals or {})
    finally:  # the instances freed and their folders removed, also when an FMU refused a call
        for fmu in instances.values():
            fmu.freeInstance()
        for folder in folders:
            shutil.rmtree(folder, ignore_errors=True)
    table = np.array(rows, dtype=float).reshape(len(rows), len(wanted))
    return {"time": np.asarray(times, dtype=float), **{key: table[:, j] for j, (key, _, _) in enumerate(wanted)}}


def _stepped(instances, variables, connections, times, start_values, record, signals):
    """`co_simulate` on instantiated FMUs: the start values, the wiring, the initialisation and the steps; the
    recorded (name, getter, value reference) and the rows recorded."""
    for name, values in start_values.items():
        for variable, value in values.items():
            v = variables[name][variable]
            _setter(instances[name], v)([v.valueReference], [value])
    links = {}
    for source, target in connections:
        (s_fmu, s_var), (t_fmu, t_var) = source.split(".", 1), target.split(".", 1)
        s, t = variables[s_fmu][s_var], variables[t_fmu][t_var]
        links.setdefault(t_fmu, []).append((_getter(instances[s_fmu], s), s.valueReference,
                                            _setter(instances[t_fmu], t), t.valueReference))
    external = {}
    for key, function in signals.items():
        name, variable = key.split(".", 1)
        v = variables[name][variable]
        external.setdefault(name, []).append((function, _setter(instances[name], v), v.valueReference))

    def exchange(name, t):
        for function, put, vr in external.get(name, ()):
            put([vr], [function(t)])
        for get, source_vr, put, target_vr in links.get(name, ()):
            put([target_vr], get([source_vr]))

    for name, fmu in instances.items():
        fmu.enterInitializationMode()
        exchange(name, float(times[0]))
        fmu.exitInitializationMode()
    wanted = [(f"{name}.{v}", _getter(instances[name], variables[name][v]), variables[name][v].valueReference)
              for name, names in record.items() for v in names]
    rows = [[get([vr])[0] for _, get, vr in wanted]]
    for t0, t1 in zip(times[:-1], times[1:]):
        for name, fmu in instances.items():
            exchange(name, float(t0))
            fmu.doStep(currentCommunicationPoint=float(t0), communicationStepSize=float(t1 - t0))
        rows.append([get([vr])[0] for _, get, vr in wanted])
    for fmu in instances.values():
        fmu.terminate()
    return wanted, rows
