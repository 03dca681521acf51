"""Generic central-difference elasticities: exact on power laws, reference scales for zero nominals."""
from types import SimpleNamespace

import pytest

from analysis import AnalysisError, Record, SweepResult, central_elasticities, normaliser, step_items, top

NOMINAL = {"k": 4.0, "offset": 0.0, "negative": -2.0}
SCALES = {"offset": 0.01}


def run(items, f):
    """Records of f(overrides) for each item, as a batch would return them."""
    return SweepResult("t", [Record(i, it, f(it["overrides"])) for i, it in enumerate(items)], 0.0)


def model(overrides):
    k = overrides.get("k", NOMINAL["k"])
    offset = overrides.get("offset", NOMINAL["offset"])
    negative = overrides.get("negative", NOMINAL["negative"])
    return {"y": (k / 4.0) ** 2.5 * (1.0 + 3.0 * offset) * (negative / -2.0) ** -1.5}


def test_central_elasticity_of_a_power_law_is_its_exponent():
    items = step_items(("k", "negative"), NOMINAL, 1e-3)
    el = central_elasticities(items, run(items, model), {"y": 1.0}, ("y",))["y"]
    assert el["k"] == pytest.approx(2.5, rel=1e-5)
    # a negative nominal is normalised by |p|: the relative change of y as p's value rises, here −(−1.5)
    assert el["negative"] == pytest.approx(1.5, rel=1e-5)


def test_a_zero_nominal_is_normalised_by_its_reference_scale():
    items = step_items(("offset",), NOMINAL, 1e-3, SCALES)
    assert [it["overrides"]["offset"] for it in items] == pytest.approx([1e-5, -1e-5])
    el = central_elasticities(items, run(items, model), {"y": 1.0}, ("y",))["y"]
    assert el["offset"] == pytest.approx(3.0 * SCALES["offset"])


def test_a_zero_nominal_without_reference_scale_is_refused_naming_it():
    with pytest.raises(AnalysisError, match="offset: its nominal value is 0"):
        step_items(("k", "offset"), NOMINAL, 1e-3)
    with pytest.raises(AnalysisError, match="offset"):
        normaliser("offset", NOMINAL, {"offset": -1.0})


def test_nominal_values_may_be_attributes_of_an_object():
    params = SimpleNamespace(**NOMINAL)
    assert step_items(("k",), params, 1e-2) == step_items(("k",), NOMINAL, 1e-2)
    assert normaliser("negative", params) == 2.0
    with pytest.raises(AnalysisError, match="missing: no numeric nominal value"):
        step_items(("missing",), params, 1e-2)


@pytest.mark.parametrize("h", [0.0, -1e-3, float("nan")])
def test_step_must_be_positive(h):
    with pytest.raises(AnalysisError, match="h: the relative step"):
        step_items(("k",), NOMINAL, h)


def test_failed_runs_and_zero_nominal_outputs_give_none():
    items = step_items(("k",), NOMINAL, 1e-3)
    sweep = run(items, model)
    sweep.records[1] = Record(1, items[1], None, "RuntimeError: boom")
    assert central_elasticities(items, sweep, {"y": 1.0}, ("y",))["y"]["k"] is None
    assert central_elasticities(items, run(items, model), {"y": 0.0}, ("y",))["y"]["k"] is None


def test_items_and_records_must_match():
    items = step_items(("k",), NOMINAL, 1e-3)
    with pytest.raises(AnalysisError, match="match one to one"):
        central_elasticities(items, SweepResult("t", [], 0.0), {"y": 1.0}, ("y",))


def test_top_orders_by_magnitude_and_skips_unknown():
    assert top({"a": 0.1, "b": -3.0, "c": None, "d": 2.0}, 2) == [("b", -3.0), ("d", 2.0)]
    assert top({"a": 0.1}, 0) == []
