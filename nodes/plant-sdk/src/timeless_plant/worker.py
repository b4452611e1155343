"""The evaluator, in a process of its own: rollouts are Python loops that would hold the GIL
for seconds and stall the simulation's event loop (seen: a sim-time episode stalled 3 s and
the learner retried it). It dies with the plant, even when the plant is killed with SIGKILL."""

import ctypes
import os
import signal

from . import evaluate, wire

PR_SET_PDEATHSIG = 1


def die_with_parent():
    """Asks the kernel to SIGTERM this process when its parent dies (Linux; else nothing)."""
    try:
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def off_the_control_path():
    """Drops the real-time priority a plant started with --rt-priority passes on to its
    children, and yields to the control path (niceness 10): a CPU-bound evaluator at SCHED_FIFO
    starves every normal process of its core (seen: three nodes silent at once, killed as stuck)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    try:
        os.nice(max(0, 10 - os.nice(0)))
    except OSError:
        pass


def evaluator(make_plant, seed, jobs, results):
    """Answers ("references",) and ("evaluate", version, policy payload) jobs until None."""
    die_with_parent()
    off_the_control_path()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the plant decides when it stops
    plant = make_plant()
    task = plant.task
    x0s = task.evaluation_set(seed)
    pool = []
    while True:
        job = jobs.get()
        if job is None:
            return
        if job[0] == "references":
            own = getattr(plant, "references", None)
            results.put(("references", own(x0s) if own else evaluate.references(make_plant, x0s, pool)))
        else:
            _, version, payload = job
            _, law = wire.policy(payload, task.n, task.m)
            results.put(("evaluated", version, evaluate.rollouts(make_plant, law, x0s, pool)))
