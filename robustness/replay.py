"""One closed-loop run as a case file, and its replay: the controller case, the bridge, the site and its gusts,
the instruments' noise seed and at most one instrument fault, with the limits, the gusts' turbulence and the
landing tolerance the study ran on, in JSON (docs/rare_failures.md gives the format).

A case replays the run exactly: the same nominal optimum (on the file's bridge and limits) and tasks
(`closed_loop_tasks`), and for the NMPC its re-plans bounded by their iterations (`REPLAY_BUDGET`), never by the
wall time; a study default changed later does not change a written case.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from controllers.errors import check_number, check_whole_number
from controllers.faults import Fault
from dynamics.errors import InputError
from dynamics.ground import GROUNDS
from dynamics.parameters import DEFAULT, SITE_FIELDS, Parameters
from dynamics.streams import check_stream, is_stream
from dynamics.wind import Turbulence
from ocp import Limits, MinimumTimeLowering

from .closed_loop import CLOSED_LOOP_CASES, CLOSED_LOOP_SITES, LANDING_RAD, closed_loop_tasks
from .ranges import FACTORS, item_maker

__all__ = ["CASE_FORMAT", "CASE_VERSION", "REPLAY_BUDGET", "CaseError", "ClosedLoopCase", "read_case", "replay",
           "write_case"]

CASE_FORMAT = "tmm3m-lowering closed-loop case"
CASE_VERSION = 1
#: How a replayed NMPC's re-plans are bounded (`controllers.nmpc.REPLAN_BUDGETS`): by their iterations, so that a
#: case gives the same run on any computer at any load.
REPLAY_BUDGET = "iterations"
#: The cases whose instruments take an injected fault (the automation's and the NMPC's; the time schedule reads
#: none).
FAULT_CASES = ("angle_engine", "angle_hydraulic", "nmpc_engine", "nmpc_hydraulic")
_KEYS = ("format", "version", "case", "parameters", "limits", "turbulence", "landing_rad", "bridge", "site", "seed",
         "fault")
#: The keys a case file may leave out, read then as the paper's bridge, the study's limits, turbulence and landing
#: tolerance, no site and no fault (`write_case` always writes them).
_OPTIONAL = ("parameters", "limits", "turbulence", "landing_rad", "site", "fault")
_SITE_KEYS = ("wind_speed_m_s", "slope_deg", "ground", "seed")
_RANGES = {f.name: f.metadata for f in dataclasses.fields(Parameters)}  # each parameter's unit and allowed range


class CaseError(InputError):
    """A case file is unreadable or a field of it is missing, unknown or out of range: the message names it."""


@dataclass(frozen=True)
class ClosedLoopCase:
    """One closed-loop run: its controller case, its nominal bridge and the batch item `ClosedLoopTask` takes.

    Parameters
    ----------
    case : str
        A key of CLOSED_LOOP_CASES.
    base : Parameters
        The nominal bridge the study ran on (its optimum is the schedules').
    item : dict
        {"x", "overrides", "seed"} and optionally "site" and "fault" (`ClosedLoopTask`).
    limits : Limits
        The limits the study ran on (its optimum's and every run's check).
    turbulence : Turbulence
        The turbulence a site's gusts are drawn with (the study's site class's).
    landing_rad : float
        The landing requirement [rad] (|span above horizontal| when the drum stops).
    """

    case: str
    base: Parameters
    item: dict
    limits: Limits = field(default_factory=Limits)
    turbulence: Turbulence = CLOSED_LOOP_SITES.turbulence
    landing_rad: float = LANDING_RAD

    def to_dict(self) -> dict:
        """The case file's content."""
        return _content(self.case, self.item, self.base, self.limits, self.turbulence, self.landing_rad)


def _content(case: str, item: dict, base: Parameters, limits: Limits, turbulence: Turbulence,
             landing_rad: float) -> dict:
    """A case file's content from a run's item (or record) and what the study ran it on."""
    return {"format": CASE_FORMAT, "version": CASE_VERSION, "case": case, "parameters": base.to_dict(),
            "limits": limits.to_dict(), "turbulence": turbulence.to_dict(), "landing_rad": landing_rad,
            "bridge": {k: item[k] for k in ("x", "overrides") if k in item}, "site": item.get("site"),
            "seed": item.get("seed"), "fault": item.get("fault")}


def write_case(path: Path | str, case: str, item: dict, base: Parameters = DEFAULT, limits: Limits | None = None,
               turbulence: Turbulence = CLOSED_LOOP_SITES.turbulence, landing_rad: float = LANDING_RAD
               ) -> ClosedLoopCase:
    """Write one run as a case file (checked as `read_case` checks it before anything is written; the file appears
    whole or not at all).

    Parameters
    ----------
    path : Path or str
        The JSON file.
    case : str
        The controller case (a key of CLOSED_LOOP_CASES).
    item : dict
        The run's batch item or its record (its x, overrides, seed, site and fault are read).
    base : Parameters
        The nominal bridge the study ran on.
    limits : Limits or None
        The limits the study ran on; None: the defaults (the closed-loop study's).
    turbulence : Turbulence
        The turbulence of the site's gusts (the closed-loop study: `CLOSED_LOOP_SITES`').
    landing_rad : float
        The landing requirement [rad] (the closed-loop study: `LANDING_RAD`).

    Returns
    -------
    ClosedLoopCase
        The case written.
    """
    parsed = _parse(_content(case, item, base, limits or Limits(), turbulence, landing_rad), str(path))
    path = Path(path)
    scratch = path.with_name(f".{path.name}.partial")
    try:
        scratch.write_text(json.dumps(parsed.to_dict(), indent=2) + "\n", encoding="utf-8")
        os.replace(scratch, path)
    except BaseException:
        scratch.unlink(missing_ok=True)
        raise
    return parsed


def read_case(path: Path | str) -> ClosedLoopCase:
    """Read and check a case file.

    Parameters
    ----------
    path : Path or str
        The JSON file.

    Returns
    -------
    ClosedLoopCase
        Its case; a bad file raises CaseError naming the field, its unit and its allowed range.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CaseError(f"case file {path}: not a readable JSON file ({exc})") from None
    return _parse(data, str(path))


def replay(case: ClosedLoopCase) -> dict:
    """Run a case: the nominal optimum on its base bridge, its case's task (NMPC re-plans within REPLAY_BUDGET).

    Parameters
    ----------
    case : ClosedLoopCase
        The case.

    Returns
    -------
    dict
        The item and the task's record (`ClosedLoopTask`: landed, failed, refused, margin, margins, binding, ...).
    """
    task = closed_loop_tasks(MinimumTimeLowering(case.base, case.limits).solve(), (case.case,))[case.case]
    task = dataclasses.replace(task, replan_budget=REPLAY_BUDGET, turbulence=case.turbulence,
                               landing_rad=case.landing_rad)
    return {**case.item, **task(case.item)}


def _parse(data, where: str) -> ClosedLoopCase:
    """The case of a file's content; CaseError names the first bad field."""
    def bad(field: str, why: str) -> CaseError:
        return CaseError(f"case file {where}: {field}: {why}")

    def checked(prefix: str, check, *args, **kwargs):
        try:
            return check(*args, **kwargs)
        except InputError as exc:
            raise CaseError(f"case file {where}: {prefix}{exc}") from None

    if not isinstance(data, dict):
        raise bad("(top level)", f"a JSON object with {', '.join(_KEYS)}, got {type(data).__name__}")
    _keys(data, _KEYS, _OPTIONAL, "", bad)
    if data["format"] != CASE_FORMAT:
        raise bad("format", f"{CASE_FORMAT!r}, got {data['format']!r}")
    if type(data["version"]) is not int or data["version"] != CASE_VERSION:
        raise bad("version", f"{CASE_VERSION} (the only format this toolkit reads), got {data['version']!r}")
    case = data["case"]
    if case not in CLOSED_LOOP_CASES:
        raise bad("case", f"one of {', '.join(CLOSED_LOOP_CASES)}, got {case!r}")
    parameters = data.get("parameters") or {}
    if not isinstance(parameters, dict):
        raise bad("parameters", f"an object of Parameters fields (the nominal bridge), got {parameters!r}")
    base = checked("parameters: ", DEFAULT.replace, **parameters)
    if not base.paper_site:
        raise bad("parameters", "the nominal bridge on the paper's level, rigid, windless site (its "
                                f"{', '.join(SITE_FIELDS)} 0): the case's site is its site field")
    limits = _table(data, "limits", Limits(), checked, bad)
    turbulence = _table(data, "turbulence", CLOSED_LOOP_SITES.turbulence, checked, bad)
    landing_rad = data.get("landing_rad", LANDING_RAD)
    checked("", check_number, "landing_rad", "rad", landing_rad, 0.0, math.pi / 2, low_open=True)
    item = {"seed": checked("", _seed, "seed", data["seed"])}
    bridge = data["bridge"]
    if not isinstance(bridge, dict) or not bridge or set(bridge) - {"x", "overrides"}:
        raise bad("bridge", f"an object with x (the factors) and/or overrides (parameters), got {bridge!r}")
    made = None
    if "x" in bridge:
        item["x"] = _factors(bridge["x"], checked, bad)
        made = item_maker(FACTORS, base)([item["x"][f.name] for f in FACTORS])["overrides"]
    overrides = bridge.get("overrides", made)
    if not isinstance(overrides, dict):
        raise bad("bridge.overrides", f"an object of Parameters fields and values, got {overrides!r}")
    checked("bridge.overrides: ", base.replace, **overrides)
    on_site = sorted(set(overrides) & set(SITE_FIELDS))
    if on_site:
        raise bad("bridge.overrides", f"the bridge's parameters, not its site ({', '.join(on_site)}): the case's "
                                      "site is its site field")
    if made is not None and (set(overrides) != set(made)
                             or any(not math.isclose(overrides[k], v, rel_tol=1e-9) for k, v in made.items())):
        raise bad("bridge.overrides", f"not those its x makes on the nominal bridge ({made})")
    item["overrides"] = {k: float(v) for k, v in overrides.items()}
    if data.get("site") is not None:
        item["site"] = _site(data["site"], checked, bad)
    if data.get("fault") is not None:
        if case not in FAULT_CASES:
            raise bad("fault", f"only the cases {', '.join(FAULT_CASES)} take an instrument fault; {case} has none")
        fault = data["fault"]
        if not isinstance(fault, dict):
            raise bad("fault", f"an object with sensor, kind, start_s [s] and magnitude [N or counts], got {fault!r}")
        _keys(fault, ("sensor", "kind", "start_s", "magnitude"), ("magnitude",), "fault.", bad)
        item["fault"] = dataclasses.asdict(checked("fault.", Fault, **fault))
    return ClosedLoopCase(case, base, item, limits, turbulence, float(landing_rad))


def _table(data: dict, key: str, default, checked, bad):
    """A Limits or Turbulence from its object of fields (each field checked by its class), or the default."""
    values = data.get(key)
    if values is None:
        return default
    if not isinstance(values, dict):
        raise bad(key, f"an object of {type(default).__name__} fields, got {values!r}")
    return checked(f"{key}: ", default.replace, **values)


def _keys(data: dict, keys: tuple[str, ...], optional: tuple[str, ...], prefix: str, bad) -> None:
    """Refuse a missing or an unknown key, naming it."""
    missing = [k for k in keys if k not in data and k not in optional]
    unknown = sorted(set(data) - set(keys))
    if missing or unknown:
        field = (missing or unknown)[0]
        raise bad(f"{prefix}{field}", "missing" if missing else f"unknown (the fields: {', '.join(keys)})")


def _factors(x, checked, bad) -> dict:
    """The factors' values, every factor given and each within its sampled range."""
    names = [f.name for f in FACTORS]
    if not isinstance(x, dict) or set(x) != set(names):
        raise bad("bridge.x", f"an object with every factor ({', '.join(names)}), got {x!r}")
    return {f.name: checked("", check_number, f"bridge.x.{f.name}", f.unit, x[f.name], f.low, f.high)
            for f in FACTORS}


def _site(site, checked, bad) -> dict:
    """The site: steady wind, slope, ground and gust seed, each within the bridge's range."""
    if not isinstance(site, dict):
        raise bad("site", f"null or an object with {', '.join(_SITE_KEYS)}, got {site!r}")
    _keys(site, _SITE_KEYS, (), "site.", bad)
    if site["ground"] not in GROUNDS:
        raise bad("site.ground", f"one of {', '.join(sorted(GROUNDS))}, got {site['ground']!r}")
    wind, slope = (_RANGES[name] for name in ("wind_speed_m_s", "slope_rad"))
    return {"wind_speed_m_s": checked("", check_number, "site.wind_speed_m_s", "m/s", site["wind_speed_m_s"],
                                      wind["low"], wind["high"]),
            "slope_deg": checked("", check_number, "site.slope_deg", "°", site["slope_deg"],
                                 math.degrees(slope["low"]), math.degrees(slope["high"])),
            "ground": site["ground"], "seed": checked("", _seed, "site.seed", site["seed"])}


def _seed(name: str, value: object):
    """A case's seed: a whole number ≥ 0, or a Gaussian stream (a list of [seed, weight] pairs, `dynamics.streams`)."""
    if is_stream(value):
        return [list(term) for term in check_stream(value, name)]
    return check_whole_number(name, value, 0)
