"""The operating envelope of the span lowering: over wind × slope × ground, is there a minimum-time schedule
within every limit, how long does it take, and which limit binds? Each site is one cold solve, on Dask.

Then the robust schedule of a site class (`robustness.site_class`): one triggered schedule for every corner of
the class, its cost in time against each corner's own optimum, and its check on gusty sites it was not
designed on.

Writes results/envelope/: summary.json, report.md (the operator's table: the winds allowed on each slope and
ground; the site class), envelope_<ground>.png (lowering time over wind × slope, the binding limit where there
is no schedule), site_class.png and robust_schedule.json (the class's schedule as a PLC loads it). An
interrupted run resumes from <out>.checkpoint/ (removed when the study finishes; a folder there that is not a
checkpoint is refused, never deleted).

The limits are the defaults, or those of --limits (a [limits] table); a [limits] table in --params is refused,
and so is a site in it (the grid sets the site).
"""
from __future__ import annotations

import itertools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis import DEFAULT_WORKERS, Runner, run_batch
from dynamics.ground import GROUNDS
from dynamics.errors import InputError
from dynamics.parameters import Parameters
from dynamics.wind import WIND_SPEED_LIMIT_M_S
from ocp import Limits
from robustness.envelope import (ENVELOPE_MAX_ITERATIONS, MARGIN_BINDING, InterlockTask, SiteTask, allowed_winds,
                                 feasible_wind_ranges, site_ranges, start_limits)
from robustness.site_class import SiteClass, check_site_class, precheck_corners
from studies.batch_options import (add_batch_options, check_counts, finish_checkpoint, fresh_checkpoint, runs_bound,
                                   with_checkpoint)
from studies.common import base_parser, finite, load_parameters, progress, refuse_site, study_main
from studies.reports.envelope import render

GRIDS = {  # the grid (at least 10 winds × 7 slopes × 3 grounds) and a quick look
    "full": {"winds": list(np.arange(-25.0, 25.1, 5.0)), "slopes": list(np.linspace(-10.0, 10.0, 7)),
             "grounds": list(GROUNDS)},
    "quick": {"winds": [-10.0, -5.0, 0.0, 5.0], "slopes": [-5.0, 0.0, 5.0], "grounds": ["rigid", "soft"]},
}
SLOPE_LIMIT_DEG = math.degrees(0.2)  # Parameters.slope_rad's range
GUSTS = {"full": 100, "quick": 20}  # gusty sites the site class's schedule is checked on
CLASS_FLAGS = {"head_wind_m_s": "--class-head-wind", "tail_wind_m_s": "--class-tail-wind",
               "slope_min_deg": "--class-slopes MIN", "slope_max_deg": "--class-slopes MAX",
               "grounds": "--class-grounds"}


def parse(argv):
    parser = base_parser("envelope", __doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a small grid (4 winds × 3 slopes × 2 grounds)")
    parser.add_argument("--limits", type=Path, metavar="FILE.toml",
                        help="limits file ([limits] table) every site's schedule and the site class must meet "
                             "(default: ocp.Limits())")
    parser.add_argument("--winds", type=float, nargs="+", metavar="M_S",
                        help=f"signed wind speeds [m/s], + towards the gap, within ±{WIND_SPEED_LIMIT_M_S:g}; "
                             "must include 0 (default -25 to 25 by 5)")
    parser.add_argument("--slopes", type=float, nargs="+", metavar="DEG",
                        help=f"slopes [°], + rising towards the gap, within ±{SLOPE_LIMIT_DEG:.2f} (0.2 rad; default 7 "
                             "from -10 to 10)")
    parser.add_argument("--grounds", nargs="+", choices=sorted(GROUNDS), help="ground classes (default all)")
    default = SiteClass()
    parser.add_argument("--class-head-wind", type=float, default=default.head_wind_m_s, metavar="M_S",
                        help=f"the site class's strongest mean head wind [m/s], 0-25 (default {default.head_wind_m_s:g})")
    parser.add_argument("--class-tail-wind", type=float, default=default.tail_wind_m_s, metavar="M_S",
                        help=f"the site class's strongest mean tail wind [m/s], 0-25; the start alone limits it to "
                             f"~3 m/s (default {default.tail_wind_m_s:g})")
    parser.add_argument("--class-slopes", type=float, nargs=2, metavar=("MIN_DEG", "MAX_DEG"),
                        default=[default.slope_min_deg, default.slope_max_deg],
                        help=f"the site class's slopes [°] (default {default.slope_min_deg:g} {default.slope_max_deg:g})")
    parser.add_argument("--class-grounds", nargs="+", choices=sorted(GROUNDS), default=list(default.grounds),
                        help=f"the site class's grounds (default {' '.join(default.grounds)})")
    parser.add_argument("--gusts", type=int, metavar="N",
                        help=f"gusty sites the class's schedule is checked on, 1 to {runs_bound()[0]} (default "
                             f"{GUSTS['full']}, --quick {GUSTS['quick']})")
    parser.add_argument("--no-site-class", action="store_true", help="the envelope grid only")
    add_batch_options(parser, DEFAULT_WORKERS)
    args = parser.parse_args(argv)
    grid = dict(GRIDS["quick" if args.quick else "full"])
    for key in ("winds", "slopes", "grounds"):
        if getattr(args, key):
            grid[key] = getattr(args, key)
    grid["winds"], grid["slopes"] = sorted(set(map(float, grid["winds"]))), sorted(set(map(float, grid["slopes"])))
    bad_wind = [w for w in grid["winds"] if not abs(w) <= WIND_SPEED_LIMIT_M_S]
    if bad_wind:
        parser.error(f"--winds [m/s], allowed [-{WIND_SPEED_LIMIT_M_S:g}, {WIND_SPEED_LIMIT_M_S:g}]: got {bad_wind}")
    if 0.0 not in grid["winds"]:
        parser.error("--winds: must include 0 (the allowed winds are counted from calm air)")
    bad_slope = [s for s in grid["slopes"] if not abs(s) <= SLOPE_LIMIT_DEG]
    if bad_slope:
        parser.error(f"--slopes [°], allowed [-{SLOPE_LIMIT_DEG:.2f}, {SLOPE_LIMIT_DEG:.2f}] (0.2 rad): got {bad_slope}")
    args.gusts = GUSTS["quick" if args.quick else "full"] if args.gusts is None else args.gusts
    if args.gusts < 1 and not args.no_site_class:
        parser.error(f"--gusts: at least 1 gusty site, got {args.gusts}")
    check_counts(parser, [("--gusts", args.gusts, 0, *runs_bound())])
    try:
        args.site_class = None if args.no_site_class else SiteClass(
            args.class_head_wind, args.class_tail_wind, args.class_slopes[0], args.class_slopes[1],
            tuple(args.class_grounds))
    except InputError as exc:
        message = str(exc)
        for field, flag in CLASS_FLAGS.items():
            message = message.replace(field, flag)
        parser.error(message)
    args.grid = grid
    return with_checkpoint(parser, args)


@dataclass
class EnvelopeResult:
    """The study's summary (summary.json) and the site class's corner runs (for its figure)."""

    summary: dict
    curves: dict


def run(args) -> EnvelopeResult:
    """Solve the minimum-time problem on every site of the grid."""
    t_start = time.perf_counter()
    params: Parameters = load_parameters(args.params, limits_flag=True)
    refuse_site(params, args.params, "the envelope varies the site itself: give the bridge on a level, rigid, "
                                     "windless site and the grid with --winds, --slopes, --grounds")
    limits, grid = (Limits.from_toml(args.limits) if args.limits else Limits()), args.grid
    if args.site_class is not None:  # a class that cannot be served is refused before the grid runs
        precheck_corners(args.site_class, params, limits)
    items = [{"wind_speed_m_s": w, "slope_deg": s, "ground": g}
             for g, s, w in itertools.product(grid["grounds"], grid["slopes"], grid["winds"])]
    fresh_checkpoint(args)
    with Runner("serial" if args.serial else args.scheduler, n_workers=args.workers) as runner:
        progress(f"{len(items)} sites on {runner.describe()}; checkpoint {args.checkpoint}")
        sweep = run_batch(runner, "envelope", SiteTask(params, limits), items, checkpoint=args.checkpoint,
                          context={"base": params.to_dict(), "limits": limits.to_dict()}, chunk_size=1,
                          progress=progress)
        sites = [{**r.inputs, **(r.outputs or {"feasible": False, "lowering_time_s": None, "binding": ["error"],
                                                "reason": r.error, "start_tension_N": None})} for r in sweep.records]
        checks = [{**{k: s[k] for k in ("wind_speed_m_s", "slope_deg", "ground", "binding")}, "range": span, "seed": k}
                  for k, (s, span) in enumerate(zip(sites, site_ranges(sites)))]
        interlock = run_batch(runner, "interlock", InterlockTask(params, limits), checks, checkpoint=args.checkpoint,
                              context={"base": params.to_dict(), "limits": limits.to_dict()}, chunk_size=8,
                              progress=progress)
        for site, record in zip(sites, interlock.records):
            site.update(record.outputs or {"interlock_refused": True, "interlock_reason": f"error: {record.error}"})
        description = runner.describe()
        site_class, curves = (None, {}) if args.site_class is None else \
            check_site_class(runner, args.site_class, params, limits, args.gusts, args.checkpoint, progress)
    return EnvelopeResult(finite({
        "grid": grid, "parameters": params.to_dict(), "limits": limits.to_dict(), "runner": description,
        "max_iterations": ENVELOPE_MAX_ITERATIONS, "margin_binding": MARGIN_BINDING,
        "grounds": {g: {"soil_modulus_Pa": GROUNDS[g].soil_modulus_Pa, "source": GROUNDS[g].source,
                        "outrigger_compliance_m_N": GROUNDS[g].outrigger_compliance_m_N,
                        "tyre_compliance_m_N": GROUNDS[g].tyre_compliance_m_N} for g in grid["grounds"]},
        "sites": sites, "allowed": allowed_table(sites, grid),
        "start_limits": {g: start_limits(params, limits, g) for g in grid["grounds"]},
        "site_class": site_class,
        "failures": sweep.failure_report(), "elapsed_s": time.perf_counter() - t_start,
    }), curves)


def allowed_table(sites: list[dict], grid: dict) -> list[dict]:
    """Per ground and slope: the strongest head and tail winds with a schedule (contiguous from calm air)."""
    rows = []
    for ground, slope in itertools.product(grid["grounds"], grid["slopes"]):
        line = sorted((s for s in sites if s["ground"] == ground and s["slope_deg"] == slope),
                      key=lambda s: s["wind_speed_m_s"])
        winds, feasible = [s["wind_speed_m_s"] for s in line], [s["feasible"] for s in line]
        head, tail = allowed_winds(winds, feasible)
        calm = next(s for s in line if s["wind_speed_m_s"] == 0.0)
        rows.append({"ground": ground, "slope_deg": slope, "head_wind_max_m_s": head, "tail_wind_max_m_s": tail,
                     "head_at_grid_edge": head is not None and -head == winds[0],
                     "tail_at_grid_edge": tail is not None and tail == winds[-1],
                     "wind_ranges_m_s": feasible_wind_ranges(winds, feasible),
                     "calm_lowering_time_s": calm["lowering_time_s"], "calm_reason": calm.get("reason", "")})
    return rows


def main(argv: list[str] | None = None) -> int:
    return study_main("envelope", argv, parse, run, render, finish=finish_checkpoint)


if __name__ == "__main__":
    sys.exit(main())
