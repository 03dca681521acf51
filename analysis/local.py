"""Local sensitivities: normalised elasticities (∂y/∂p)·|p|/y by central finite differences.

`step_items` gives two items per parameter, p ± h·|p| (its "overrides" are the perturbed value), to be
run as one batch; `central_elasticities` turns the batch's records into (∂y/∂p)·|p|/y, the relative
change of y per relative increase of p's value: the elasticity (∂y/∂p)·p/y for p > 0, its negative for
p < 0. A parameter whose nominal value is zero has no elasticity: it is normalised by a reference scale
s the caller gives instead, (∂y/∂p)·s/y, the relative change of y for a step of one reference scale.

The nominal values are a mapping name -> value or any object with those attributes (e.g. a frozen
dataclass of parameters): this module reads them and knows nothing of what they mean.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Sequence

from .batch import SweepResult
from .errors import AnalysisError

__all__ = ["central_elasticities", "normaliser", "step_items", "top"]


def _value(nominal: Any, name: str) -> float:
    try:
        value = nominal[name] if isinstance(nominal, Mapping) else getattr(nominal, name)
        value = float(value)
    except (KeyError, AttributeError, TypeError, ValueError):
        raise AnalysisError(f"{name}: no numeric nominal value in {type(nominal).__name__}") from None
    if not math.isfinite(value):
        raise AnalysisError(f"{name}: nominal value must be finite, got {value}")
    return value


def normaliser(name: str, nominal: Any, reference_scale: Mapping[str, float] | None = None) -> float:
    """|p| for a relative elasticity, or the reference scale of a parameter whose nominal value is zero.

    Parameters
    ----------
    name : str
        The parameter.
    nominal : mapping or object
        Nominal values: ``nominal[name]`` of a mapping, else ``getattr(nominal, name)``.
    reference_scale : mapping of str to float, optional
        Positive scales of the parameters whose nominal value is zero, in their units.

    Returns
    -------
    float
        The positive scale of the parameter's step and of its elasticity.
    """
    value = _value(nominal, name)
    if value != 0.0:
        return abs(value)
    scale = (reference_scale or {}).get(name)
    if scale is None or not scale > 0.0:
        raise AnalysisError(f"{name}: its nominal value is 0, so it needs a positive reference_scale, got {scale!r}")
    return float(scale)


def step_items(names: Sequence[str], nominal: Any, h: float,
               reference_scale: Mapping[str, float] | None = None) -> list[dict]:
    """Two batch items per parameter, p ± h·normaliser(p).

    Parameters
    ----------
    names : sequence of str
        The parameters to perturb, at least one.
    nominal : mapping or object
        Nominal values (see `normaliser`).
    h : float
        Relative step, > 0.
    reference_scale : mapping of str to float, optional
        Scales of the parameters whose nominal value is zero (see `normaliser`).

    Returns
    -------
    list of dict
        ``{"parameter", "sign" (+1 or -1), "step": h, "overrides": {parameter: perturbed value}}``, the +
        item first for each parameter.
    """
    if len(names) == 0:
        raise AnalysisError("names: give at least one parameter to perturb")
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0.0):
        raise AnalysisError(f"h: the relative step must be a finite number > 0, got {h!r}")
    items = []
    for name in names:
        value = _value(nominal, name)
        delta = h * normaliser(name, nominal, reference_scale)
        for sign in (1, -1):
            items.append({"parameter": name, "sign": sign, "step": h, "overrides": {name: value + sign * delta}})
    return items


def central_elasticities(items: list[dict], sweep: SweepResult, nominal_outputs: Mapping[str, Any],
                         outputs: Sequence[str]) -> dict[str, dict[str, float | None]]:
    """Elasticities from the ± pairs of `step_items` and the batch that ran them.

    Parameters
    ----------
    items : list of dict
        Items of `step_items` (possibly of several steps), in the order they were run.
    sweep : SweepResult
        The batch of those items: one record per item, same order.
    nominal_outputs : mapping
        The outputs at the nominal values (y0).
    outputs : sequence of str
        The outputs to differentiate.

    Returns
    -------
    dict
        {output: {parameter: (y+ − y−)/(2h)/y0 = (∂y/∂p)·normaliser(p)/y0}}; None where a run failed, an
        output is None, or y0 is zero or None. With several steps of one parameter, the last step's value is kept.
    """
    if len(items) != len(sweep.records):
        raise AnalysisError(f"items ({len(items)}) and sweep records ({len(sweep.records)}) must match one to one")
    pairs: dict[tuple[str, float], dict[int, dict | None]] = {}
    for item, record in zip(items, sweep.records):
        try:
            key, sign = (item["parameter"], item["step"]), item["sign"]
        except (KeyError, TypeError):
            raise AnalysisError(f"items: need 'parameter', 'step' and 'sign' (from step_items), got {item!r}") from None
        pairs.setdefault(key, {})[sign] = record.outputs if record.ok else None
    result: dict[str, dict[str, float | None]] = {out: {} for out in outputs}
    for (name, h), runs in pairs.items():
        for out in outputs:
            plus, minus, y0 = (runs.get(1) or {}).get(out), (runs.get(-1) or {}).get(out), nominal_outputs.get(out)
            if plus is None or minus is None or not y0:
                result[out][name] = None
            else:
                result[out][name] = float((plus - minus) / (2 * h) / y0)  # δ = h·norm: (Δy/2δ)·norm/y0
    return result


def top(elasticities: Mapping[str, float | None], n: int) -> list[tuple[str, float]]:
    """The parameters with the largest |elasticity|.

    Parameters
    ----------
    elasticities : mapping of str to float or None
        {parameter: elasticity} of one output; None values are skipped.
    n : int
        How many, ≥ 0.

    Returns
    -------
    list of (str, float)
        At most n (parameter, elasticity) pairs, largest magnitude first.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise AnalysisError(f"n: must be an integer ≥ 0, got {n!r}")
    known = [(k, v) for k, v in elasticities.items() if v is not None]
    return sorted(known, key=lambda kv: -abs(kv[1]))[:n]
