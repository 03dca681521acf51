"""The NMPC's re-plan as a program without Python: a stored re-plan solved by the compiled program gives the plan
the planner's own solve gives (same iterations, same numbers), and bad inputs are refused by name."""
import numpy as np
import pytest

from controllers import replan_program
from controllers.estimation import bridge_parameters
from controllers.nmpc import Plan
from controllers.replan import ShrinkingHorizonPlanner
from controllers.replan_program import (
    build_replan_program,
    read_replan_inputs,
    read_replan_outputs,
    run_replan_program,
    write_replan_inputs,
)
from dynamics import ccache
from dynamics.ccache import find_compiler
from dynamics.errors import SimulationError
from dynamics.parameters import DEFAULT
from ocp import MinimumTimeLowering

#: The estimated bridge of the re-plan: a softer cable, a heavier span than the design's.
FACTORS = (0.9, 1.05, 1.0, 1.0)


@pytest.fixture(scope="module", params=["primal-dual", "primal"])
def planner(request):
    """The NMPC's planner on the full-space NLP by IPOPT (the program's solver), warm-starting from the plan's
    multipliers or from its variables only (a cold start of IPOPT's multipliers): a program each."""
    return ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30), warm_start=request.param,
                                   formulation="full-space", solver="ipopt")


@pytest.fixture(scope="module")
def replan(nominal_optimum):
    """A re-plan's arguments on the perturbed bridge, a period after the plan it replaces (the design optimum
    re-planned on the coarse mesh at 9 s, as the controller would), from that plan's state at 10 s."""
    _, design = nominal_optimum
    bridge = bridge_parameters(design.parameter_vector, FACTORS)
    first = ShrinkingHorizonPlanner(MinimumTimeLowering(DEFAULT, intervals=30), warm_start="primal",
                                    formulation="full-space", solver="ipopt")
    x9 = design.collocation.sample(np.array([9.0]))[0]
    previous = Plan(9.0, first.solve(9.0, x9, bridge, DEFAULT.transmission_ratio, Plan(0.0, design.collocation)))
    assert previous.collocation.success
    x10 = previous.collocation.sample(np.array([1.0]))[0]
    return 10.0, x10, bridge, DEFAULT.transmission_ratio, previous


def test_the_inputs_file_holds_what_the_planner_gives_ipopt_and_bad_files_are_named(planner, replan, tmp_path):
    path = tmp_path / "inputs.bin"
    stored = write_replan_inputs(path, planner, *replan)
    expected = planner.inputs(*replan)
    data = planner.transcription.data(expected.problem)
    back = read_replan_inputs(path)
    assert np.array_equal(back.guess, expected.guess)
    for name in ("p", "lbx", "ubx", "lbg", "ubg"):
        assert np.array_equal(getattr(back.data, name), getattr(data, name), equal_nan=True)
    assert back.warm == stored.warm == (expected.multipliers is not None)
    if back.warm:
        assert np.array_equal(back.lam_x0, expected.multipliers.lam_x)
        assert np.array_equal(back.lam_g0, expected.multipliers.lam_g)
    raw = path.read_bytes()
    for damaged, message in ((raw[:-8], "shorter"), (raw + b"\0" * 8, "longer"), (b"JUNK" + raw[4:], "not a re-plan"),
                             (raw[:8] + (3).to_bytes(8, "little") + raw[16:], "version 3")):
        path.write_bytes(damaged)
        with pytest.raises(SimulationError, match=message):
            read_replan_inputs(path)
    with pytest.raises(SimulationError, match="cannot be read"):
        read_replan_inputs(tmp_path / "missing.bin")
    with pytest.raises(SimulationError, match="not a re-plan outputs file"):
        read_replan_outputs(tmp_path / "inputs.bin", planner, stored)


def test_without_a_compiler_or_ipopt_the_build_names_what_is_missing(planner, monkeypatch, tmp_path):
    monkeypatch.setenv(ccache.CACHE_ENV, str(tmp_path / "empty cache"))
    monkeypatch.setattr(ccache, "find_compiler", lambda: None)
    with pytest.raises(SimulationError, match="needs a C compiler, but none of"):
        build_replan_program(planner, tmp_path / "program")
    monkeypatch.setattr(replan_program, "_casadi_folder", lambda: tmp_path)
    with pytest.raises(SimulationError, match="IpStdCInterface.h"):
        build_replan_program(planner, tmp_path / "program")
    (tmp_path / "include" / "coin-or").mkdir(parents=True)
    (tmp_path / "include" / "coin-or" / "IpStdCInterface.h").write_text("")
    with pytest.raises(SimulationError, match="libipopt.so"):
        build_replan_program(planner, tmp_path / "program")


@pytest.fixture(scope="module")
def program(planner, tmp_path_factory):
    if find_compiler() is None:
        pytest.skip("the re-plan program needs a C compiler")
    return build_replan_program(planner, tmp_path_factory.mktemp("replan"))


@pytest.mark.slow
def test_the_program_plans_as_the_planner_does(planner, replan, program, tmp_path):
    """From the same stored state the C program and the Python path take the same IPOPT iterations to the same plan
    (to 1e-6: final time, states at the nodes, controls; the multipliers too), converged or stopped at the cap."""
    inputs = write_replan_inputs(tmp_path / "inputs.bin", planner, *replan)
    report = run_replan_program(program, tmp_path / "inputs.bin", tmp_path / "outputs.bin")
    native = read_replan_outputs(tmp_path / "outputs.bin", planner, inputs)
    python = planner.solve(*replan)
    assert (native.status, native.success) == (python.status, python.success)
    assert planner.acceptable(native) == planner.acceptable(python)
    assert native.iterations == python.iterations and f"after {python.iterations} iterations" in report
    assert native.final_time_s == pytest.approx(python.final_time_s, abs=1e-6)
    np.testing.assert_allclose(native.x_nodes, python.x_nodes, rtol=0, atol=1e-6)
    np.testing.assert_allclose(native.u, python.u, rtol=0, atol=1e-6)
    assert np.isnan(native.multipliers.lam_p).all() and np.isnan(python.multipliers.lam_p).all()  # none computed
    for name in ("lam_x", "lam_g"):
        ours, theirs = getattr(native.multipliers, name), getattr(python.multipliers, name)
        np.testing.assert_allclose(ours, theirs, rtol=1e-6, atol=1e-6 * np.max(np.abs(theirs)))
    assert native.warm_started == python.warm_started
    assert native.constraint_violation == pytest.approx(python.constraint_violation, abs=1e-9)


@pytest.mark.slow
def test_a_built_program_is_found_again_without_a_compiler(planner, program, monkeypatch, tmp_path):
    monkeypatch.setattr(ccache, "find_compiler", lambda: None)
    again = build_replan_program(planner, tmp_path)
    assert again == tmp_path / "replan" and again.read_bytes() == program.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["replan", "replan_main.c", "replan_solver.c"]


@pytest.mark.slow
def test_the_program_refuses_bad_inputs_by_name(planner, replan, program, tmp_path):
    inputs = tmp_path / "inputs.bin"
    write_replan_inputs(inputs, planner, *replan)
    raw = inputs.read_bytes()
    with pytest.raises(SimulationError, match="status 2: .*cannot be opened"):
        run_replan_program(program, tmp_path / "missing.bin", tmp_path / "outputs.bin")
    resized = raw[:16] + (7).to_bytes(8, "little") + raw[24:]  # another nx
    for damaged, message in ((raw[:-8], "shorter"), (raw + b"\0" * 8, "longer"), (b"JUNK" + raw[4:], "not a re-plan"),
                             (resized, "sizes nx=7"), (raw[:40] + (1 - raw[40]).to_bytes(8, "little") + raw[48:],
                                                        "built for a")):
        inputs.write_bytes(damaged)
        with pytest.raises(SimulationError, match=f"status 2: .*{message}"):
            run_replan_program(program, inputs, tmp_path / "outputs.bin")
    assert not (tmp_path / "outputs.bin").exists()
