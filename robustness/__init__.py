"""Robustness of the lowering to uncertain bridge parameters: the factors, the cases, local sensitivities, Monte Carlo.

ranges: the uncertain factors (`Factor`, `FACTORS`) and the batch items they make (`item_maker`). cases: the
drives a study runs on many bridges (`baseline_case`, `schedule_cases`) and the outputs of one run
(`evaluate`, `CaseTask`). optimum: the minimum-time optimum as batch tasks (`solve_optimum`, `ResolveTask`).
monte_carlo: event probabilities of a sampled batch (`robustness`). local: elasticities at the nominal
bridge, used as a submodule (``local.simulated_case``, ``local.optimum``). Also as submodules: margins (a
closed-loop run's robustness margin, ``margins.run_margins``) and replay (one closed-loop run as a case file,
``replay.write_case``, ``replay.read_case``, ``replay.replay``). The sampling, batches and
statistics are `analysis`'s, which samples any object with .name, .low, .high.

>>> import robustness
>>> robustness.baseline_case(1400.0).name
'baseline_1400rpm'
>>> [f.name for f in robustness.FACTORS][:2]
['k_c', 'm_b']
"""
from . import local
from .cases import (BASELINE_RPM, CONTROLLER_CYCLE_S, OUTPUT_LABELS, OUTPUTS, OVERRUN_FACTOR, TAIL_S, Case,
                    CaseTask, DampedSchedule, baseline_case, evaluate, schedule_cases)
from .monte_carlo import flatten_probabilities, robustness
from .optimum import OptimumSpec, ResolveTask, optimum_outputs, solve_optimum
from .ranges import FACTORS, KINDS, Factor, FactorError, item_maker

__all__ = [
    "BASELINE_RPM", "CONTROLLER_CYCLE_S", "Case", "CaseTask", "DampedSchedule", "FACTORS", "Factor", "FactorError",
    "KINDS", "OUTPUTS", "OUTPUT_LABELS", "OVERRUN_FACTOR", "OptimumSpec", "ResolveTask", "TAIL_S", "baseline_case",
    "evaluate", "flatten_probabilities", "item_maker", "local", "optimum_outputs", "robustness", "schedule_cases",
    "solve_optimum",
]
