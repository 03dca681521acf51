"""Sensitivity and robustness analyses of the lowering, built on dynamics/ and ocp/ (no new physics).

batch: sweeps of independent runs on Dask (local cluster, an existing one, or serial) with checkpoints;
cases: the drives studied and the outputs of one run; ranges: the uncertain factors and their ranges;
local: elasticities (finite differences; envelope theorem and re-solves for the optimum);
optimum: the minimum-time NLP with the parameters as symbols; global_sensitivity: SALib Sobol and Morris;
monte_carlo: failure probabilities with Wilson intervals; report: figures and report.md.
"""
