"""Ctrl-C stops a solve: CasADi's IPOPT and CVODES interfaces catch it and would report an ordinary failure,
which a study would take for a result (a grid case "failed", a result written with exit 0)."""
import os
import signal
import threading

import pytest

from dynamics import DEFAULT, ConstantRpm, Simulator, Tolerances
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
