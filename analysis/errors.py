"""The one error base of the analysis package.

`analysis` knows no physics and imports nothing of the project (not `dynamics`, so not
`dynamics.errors.LoweringError` either): its errors derive from `AnalysisError`, a `ValueError`, which
a study can map to its exit code for bad input next to the toolkit's `InputError`. An error an item's
task raises is not re-raised: the batch runner keeps it as that item's failure record.
"""
from __future__ import annotations

__all__ = ["AnalysisError", "RunnerStateError"]


class AnalysisError(ValueError):
    """A size, option or call of the analysis machinery is invalid; the message names it and what is allowed.

    Raised before any work is done (before a sample is drawn or a batch is started).
    """


class RunnerStateError(AnalysisError, RuntimeError):
    """A `Runner` was used outside its ``with`` block (not started, or already closed)."""
