"""Ctrl-C stops a solve: CasADi's IPOPT and CVODES interfaces catch it and would report an ordinary failure,
which a study would take for a result (a grid case "failed", a result written with exit 0)."""
import os
import signal
import threading

import casadi as ca
import numpy as np
import pytest

from dynamics import DEFAULT, ConstantRpm, Simulator, Tolerances
from dynamics.errors import keyboard_interrupts
from ocp import MinimumTimeLowering, graded_fractions


def _interrupt_after(seconds: float) -> None:
    threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT)).start()


def test_ctrl_c_during_ipopt_is_a_keyboard_interrupt():
    problem = MinimumTimeLowering(DEFAULT)
    nlp = problem.problem()
    transcription = problem.transcription(graded_fractions(problem.intervals))
    guess = problem.guess(transcription, nlp, "trapezoid")
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN in a process started in the background
    _interrupt_after(0.2)
    with pytest.raises(KeyboardInterrupt):
        transcription.solve(guess, nlp)
    assert signal.getsignal(signal.SIGINT) is before  # the handler is put back


@pytest.mark.skipif(signal.getsignal(signal.SIGINT) is signal.SIG_IGN,
                    reason="this process was started with Ctrl-C ignored (in the background): it gets none")
def test_ctrl_c_during_cvodes_is_a_keyboard_interrupt():
    sim = Simulator(DEFAULT, tolerances=Tolerances(rtol=1e-12, atol=1e-14, method="adams"))  # slow: caught mid-run
    _interrupt_after(0.3)
    with pytest.raises(KeyboardInterrupt):
        for _ in range(100):
            sim.run(ConstantRpm(1400.0)(DEFAULT))


@pytest.mark.slow
def test_sigterm_of_a_study_run_says_nothing_was_written(tmp_path):
    """A study on the command line, sent SIGTERM once it has started: exit 143 with the message, no scratch
    folder (at most its checkpoint, kept to resume from)."""
    import subprocess
    import sys
    out = tmp_path / "X"
    run = subprocess.Popen([sys.executable, "-m", "studies.envelope", "--winds", "0", "--slopes", "0", "--grounds",
                            "rigid", "--no-site-class", "--serial", "--out", str(out)], stderr=subprocess.PIPE,
                           text=True)
    first = run.stderr.readline()  # the first progress line: the handler is in place and the sweep starts
    run.send_signal(signal.SIGTERM)
    err = first + run.stderr.read()
    assert run.wait(timeout=120) == 143
    assert "terminated (SIGTERM): nothing written; an earlier result in --out is unchanged" in err
    assert "Traceback" not in err and not out.exists()
    assert {p.name for p in tmp_path.iterdir()} <= {"X.checkpoint"}


@pytest.mark.skipif(signal.getsignal(signal.SIGINT) is signal.SIG_IGN,
                    reason="this process was started with Ctrl-C ignored (in the background): it gets none")
def test_ctrl_c_inside_casadis_numpy_conversion_is_a_keyboard_interrupt():
    """A SIGINT while a DM becomes a numpy array: CasADi's SWIG layer reports it as a SystemError, which the block
    raises as the KeyboardInterrupt."""
    matrix = ca.DM.ones(3000, 20)  # most of each conversion's time is in CasADi's Python code
    before = signal.getsignal(signal.SIGINT)
    _interrupt_after(0.05)
    with pytest.raises(KeyboardInterrupt):
        with keyboard_interrupts():
            for _ in range(100000):
                np.asarray(matrix)
    assert signal.getsignal(signal.SIGINT) is before


def _raised(make):
    try:
        make()
    except BaseException as exc:  # noqa: BLE001 - the test reads the chain of whatever was raised
        return exc
    raise AssertionError("nothing raised")


def test_an_interrupt_is_found_through_causes_and_contexts_but_not_a_suppressed_one():
    """SWIG's shape (a SystemError caused by the interrupt, a TypeError raised while handling it) is an interrupt;
    an error raised `from None` while an interrupt unwinds, or one with no interrupt in its chain, is not."""
    from dynamics.errors import caused_by_interrupt

    def swig():
        try:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as interrupt:
                raise SystemError("returned a result with an exception set") from interrupt
        except SystemError:
            raise TypeError("Implicit conversion of symbolic CasADi type to numeric matrix not supported.")

    def suppressed():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise ValueError("a bug in a cleanup") from None

    assert caused_by_interrupt(_raised(swig)) and caused_by_interrupt(KeyboardInterrupt())
    assert not caused_by_interrupt(_raised(suppressed)) and not caused_by_interrupt(_raised(lambda: 1 / 0))
