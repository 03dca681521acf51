"""The paper's own numbers: lowering times of eq. (18), ≈46 kN at the end, peak under 162 kN."""
import numpy as np
import pytest

from dynamics.calibration import CALIBRATION_RPM, CALIBRATION_TIME_S, calibrate_transmission_ratio, lowering_time_s
from dynamics.model import PAPER_VARIANT
from dynamics.parameters import DEFAULT
from dynamics.survey import (PAPER_END_TENSION_N, PAPER_RPMS, TENSION_LIMIT_N, constant_rpm_survey, fit_power_law,
                             paper_fit_time_s)


@pytest.fixture(scope="module")
def paper_survey():
    return constant_rpm_survey(DEFAULT, PAPER_RPMS, PAPER_VARIANT)


def test_all_ten_lowering_times_within_1_percent_of_eq_18(paper_survey):
    cases, _ = paper_survey
    for case in cases:
        assert case.lowering_time_s == pytest.approx(float(paper_fit_time_s(case.rpm)), rel=0.01)


def test_end_tension_is_the_papers_46_kN_and_peak_below_limit(paper_survey):
    cases, _ = paper_survey
    for case in cases:
        assert case.end_tension_N == pytest.approx(PAPER_END_TENSION_N, rel=0.03)
        assert case.peak_tension_N < TENSION_LIMIT_N
        assert case.min_tension_N < 0  # the linear cable is pushed in the start transient


def test_misprint_6_l3_would_give_81_kN_at_the_end(paper_survey):
    """Eq. (17) with l3 instead of l5 scales the static part by l3/l5: ≈81 kN, not the paper's ≈46 kN."""
    _, trajectories = paper_survey
    end = trajectories[1400.0]
    static_end = end.outputs["static_tension_N"][-1]
    assert static_end * DEFAULT.l3 / DEFAULT.l5 == pytest.approx(81e3, rel=0.01)


def test_fit_exponent_is_minus_one(paper_survey):
    """With a constant ratio, t·n is almost constant: the fitted exponent is ≈ -1.00 (paper: -0.993)."""
    cases, _ = paper_survey
    fit = fit_power_law(np.array([c.rpm for c in cases]), np.array([c.lowering_time_s for c in cases]))
    assert fit["exponent"] == pytest.approx(-1.0, abs=0.003)


def test_default_transmission_ratio_is_the_calibrated_one():
    ratio = calibrate_transmission_ratio(DEFAULT.replace(transmission_ratio=140.0))
    assert ratio == pytest.approx(DEFAULT.transmission_ratio, rel=1e-5)
    assert lowering_time_s(DEFAULT, CALIBRATION_RPM) == pytest.approx(CALIBRATION_TIME_S, abs=1e-3)
