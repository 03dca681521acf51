"""Parameter validation and TOML persistence: every bad input names the field, its unit and range."""
import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynamics.parameters import DEFAULT, ParameterError, Parameters


def test_every_field_has_a_unit_a_reason_and_every_assumption_is_in_the_docs():
    """Table 1 fields cite the table; every other field is an assumption with its row in docs/assumptions.md."""
    assumptions = (Path(__file__).resolve().parents[2] / "docs" / "assumptions.md").read_text()
    for f in fields(Parameters):
        assert f.metadata["unit"] and len(f.metadata["doc"]) > 10, f.name
        low, high = f.metadata["low"], f.metadata["high"]
        assert low <= getattr(DEFAULT, f.name) <= high, f.name
        if not f.metadata["doc"].startswith("Table 1"):
            assert f"`{f.name}`" in assumptions, f"{f.name} is an assumption missing from docs/assumptions.md"


@pytest.mark.parametrize(
    "change, words",
    [
        ({"m_b": -5600.0}, ["m_b", "[kg]", "(0.0, inf)", "-5600.0"]),
        ({"k_c": math.nan}, ["k_c", "[N/m]", "not finite"]),
        ({"gamma6": 4.0}, ["gamma6", "[rad]", "[0.0, 3.14159"]),
        ({"b_c": -1.0}, ["b_c", "[N*s/m]", "[0.0, inf)"]),
        ({"end_centroid_angle_rad": 1.0}, ["end_centroid_angle_rad", "[-0.5, 0.5]"]),
        ({"J_b": "heavy"}, ["J_b", "not a number"]),
        ({"m1": True}, ["m1", "not a number"]),
    ],
)
def test_bad_value_names_field_unit_and_range(change, words):
    with pytest.raises(ParameterError) as info:
        DEFAULT.replace(**change)
    for word in words:
        assert word in str(info.value)


def test_unknown_key_is_rejected_with_the_known_names():
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['cable_mass'\]"):
        DEFAULT.replace(cable_mass=3.0)


def test_toml_round_trip(tmp_path):
    changed = DEFAULT.replace(k_c=2.0e6, m_b=6000.0)
    changed.to_toml(tmp_path / "p.toml")
    assert Parameters.from_toml(tmp_path / "p.toml") == changed


def test_partial_toml_keeps_defaults(tmp_path):
    (tmp_path / "p.toml").write_text("[parameters]\nk_c = 2.1e6\n")
    loaded = Parameters.from_toml(tmp_path / "p.toml")
    assert loaded == DEFAULT.replace(k_c=2.1e6)


@pytest.mark.parametrize(
    "text, message",
    [
        ("[parameters]\nk_c = \n", "not valid TOML"),
        ("", "no parameters in it"),
        ("[parameters]\n", "no parameters in it"),
        ("[parameters]\nspan_colour = 3\n", "unknown parameter"),
        ("[parameters]\nm_b = -1\n", "m_b [kg]"),
        ("[parameters]\nm_b = 'a lot'\n", "not a number"),
        ("parameters = 3\n", "expected a [parameters] table"),
    ],
)
def test_bad_toml_file(tmp_path, text, message):
    (tmp_path / "p.toml").write_text(text)
    with pytest.raises(ParameterError) as info:
        Parameters.from_toml(tmp_path / "p.toml")
    assert message in str(info.value)


def test_missing_file_is_a_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        Parameters.from_toml(tmp_path / "absent.toml")


def test_parameters_are_frozen():
    with pytest.raises(AttributeError):
        DEFAULT.m_b = 1.0


def test_non_utf8_file_is_a_parameter_error(tmp_path):
    (tmp_path / "p.toml").write_bytes("[parameters]\n# Spannweite \u00e4\nk_c = 2.1e6\n".encode("latin-1"))
    with pytest.raises(ParameterError, match="not UTF-8"):
        Parameters.from_toml(tmp_path / "p.toml")


@pytest.mark.parametrize("value", [np.int64(6000), np.float32(6000.0), np.float64(6000.0), 6000])
def test_numpy_scalars_are_numbers_and_stored_as_floats(value):
    params = DEFAULT.replace(m_b=value)
    assert params.m_b == 6000.0 and type(params.m_b) is float


@settings(max_examples=60, deadline=None)
@given(st.sampled_from([f.name for f in fields(Parameters)]), st.floats(allow_nan=True, allow_infinity=True))
def test_any_value_is_accepted_exactly_when_it_is_in_the_declared_range(name, value):
    meta = {f.name: f for f in fields(Parameters)}[name].metadata
    inside = math.isfinite(value) and (value > meta["low"] if meta["low_open"] else value >= meta["low"]) \
        and value <= meta["high"]
    past_dead_centre = inside and name in ("gamma6", "omega0_rad") and (
        value + (DEFAULT.omega0_rad if name == "gamma6" else DEFAULT.gamma6) >= math.pi)
    if past_dead_centre:  # in range, but the one rule across fields refuses it, naming both
        with pytest.raises(ParameterError, match=r"omega0_rad \+ gamma6 \[rad\], allowed < pi"):
            DEFAULT.replace(**{name: value})
    elif inside:
        assert getattr(DEFAULT.replace(**{name: value}), name) == value
    else:
        with pytest.raises(ParameterError) as info:
            DEFAULT.replace(**{name: value})
        assert info.value.args[0].startswith(f"{name} [{meta['unit']}], allowed ")


@settings(max_examples=30, deadline=None)
@given(st.dictionaries(st.sampled_from(["k_c", "m_b", "b_c", "gamma6", "R_t"]),
                       st.floats(min_value=1e-3, max_value=1.5), min_size=1))
def test_toml_round_trip_of_any_valid_change(tmp_path_factory, changes):
    params = DEFAULT.replace(**changes)
    path = tmp_path_factory.mktemp("toml") / "p.toml"
    params.to_toml(path)
    assert Parameters.from_toml(path) == params
