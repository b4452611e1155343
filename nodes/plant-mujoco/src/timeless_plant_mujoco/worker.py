"""The evaluator, in a process of its own: rollouts are pure Python loops that would hold the
GIL for seconds and stall the simulation's event loop (seen: a sim-time episode stalled 3 s
and the learner retried it)."""

import ctypes
import signal

from . import sim, wire

PR_SET_PDEATHSIG = 1


def evaluator(seed, jobs, results):
    """Answers ("references",) and ("evaluate", version, policy payload) jobs until None."""
    # Die with the plant, even when it is killed with SIGKILL: no orphan evaluator.
    try:
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass
    model = sim.load_model()
    x0s = sim.evaluation_set(seed)
    while True:
        job = jobs.get()
        if job is None:
            return
        if job[0] == "references":
            results.put(("references", sim.references(x0s, model)))
        else:
            _, version, payload = job
            _, law = wire.policy(payload, 4, 1)
            results.put(("evaluated", version, sim.evaluate(law, x0s, model)))
