"""The plant's shell: Zenoh in, one event loop over the PlantMachine, Zenoh out; evaluation
in a worker process that dies with the plant; heartbeat from a thread of its own. A plant
author calls `run` with a factory of their Plant and gets the whole contract."""

import functools
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time

from . import flags, wire, worker
from .keys import Keys
from .machine import PlantMachine

MAX_BUSY_MS = 1000


def log(msg):
    print(f"{time.strftime('%H:%M:%S')} {msg}", flush=True)


def _options(prog, description, make_plant, add_arguments, argv):
    """The parsed flags, the plant's factory and the plant (a bad flag or task exits 2)."""
    p = flags.parser(prog, description)
    if add_arguments is not None:
        add_arguments(p)
    a = p.parse_args(sys.argv[1:] if argv is None else argv)
    flags.check(p, a)
    factory = functools.partial(make_plant, a)
    try:
        plant = factory()
    except ValueError as e:
        p.error(str(e))
    if a.dt is not None:
        plant.task.dt = a.dt
    if a.nice is not None:
        os.nice(a.nice - os.nice(0))
    if a.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.rt_priority))
        except (PermissionError, OSError) as e:
            log(f"warning: SCHED_FIFO {a.rt_priority} not permitted ({e})")
    return a, factory, plant


def _heartbeat(stop, hb_pub, counters, events, machine):
    """Publishes the plant's heartbeat every 0.1 s until `stop`."""
    seq = 0
    while not stop.is_set():
        seq += 1
        busy = counters["busy_since"]
        hb_pub.put(
            wire.encode(
                {
                    "header": wire.header(seq, 0.0),
                    "node": "plant",
                    "pid": os.getpid(),
                    "handled": counters["handled"],
                    "queued": events.qsize(),
                    "malformed": counters["malformed"],
                    "rejected": machine.rejected,
                    "busy_ms": int((time.monotonic() - busy) * 1000) if busy else 0,
                    "max_busy_ms": MAX_BUSY_MS,
                    "work_us": counters["work_us"],
                }
            )
        )
        stop.wait(0.1)


def _forward_results(results, events):
    """Moves the evaluator's results into the event queue until it sends None."""
    while True:
        result = results.get()
        if result is None:
            return
        events.put(result)


def _dispatch(machine, event, t, jobs):
    """Hands one event to the machine (a policy's evaluation goes to the worker)."""
    kind = event[0]
    if kind == "episode":
        machine.handle_episode(t, *event[1])
    elif kind == "schedule":
        machine.handle_schedule(*event[1])
    elif kind == "command":
        machine.handle_command(t, *event[1])
    elif kind == "policy":
        job = machine.handle_policy(*event[1])
        if job is not None:
            jobs.put(job)
    elif kind == "spec":
        event[1].reply(event[1].key_expr, wire.encode(machine.spec()))
    elif kind == "evaluated":
        machine.handle_evaluated(event[1], event[2])
    elif kind == "references":
        machine.handle_references(event[1])


def _serve(machine, events, counters, stop, now, flush, jobs):
    """The event loop: one event (or the machine's deadline) at a time, until Shutdown or `stop`."""
    while not stop.is_set() and not machine.shutdown:
        deadline = machine.deadline()
        timeout = 0.05 if deadline is None else max(0.0, min(0.05, deadline - now()))
        try:
            event = events.get(timeout=timeout)
        except queue.Empty:
            event = None
        counters["busy_since"] = time.monotonic()
        t = now()
        if event is not None:
            _dispatch(machine, event, t, jobs)
            counters["handled"] += 1
        machine.tick(now())
        flush()
        counters["work_us"] += int((time.monotonic() - counters["busy_since"]) * 1e6)
        counters["busy_since"] = 0.0


def run(prog, description, make_plant, add_arguments=None, argv=None):
    """Runs the plant `make_plant(args)` builds until Shutdown, SIGINT or SIGTERM; returns the
    exit code (0; 1 when the session cannot open; 2 for a bad flag or task, naming it).
    `make_plant` must be a module-level function (the evaluator process builds its own plant
    with it); `add_arguments(parser)` adds the plant's own flags."""
    import zenoh

    a, factory, plant = _options(prog, description, make_plant, add_arguments, argv)
    clock = "SimTime" if a.clock == "sim" else "WallClock"
    machine = PlantMachine(plant, clock, a.seed, a.state_rate, robot=a.robot)
    # a fleet's robot lives under robot/<i>/; the learner's policy stays at the namespace
    keys = Keys(a.ns, a.robot)
    events = queue.Queue(maxsize=10000)
    spawn = multiprocessing.get_context("spawn")
    jobs, results = spawn.Queue(), spawn.Queue()
    evaluator = spawn.Process(target=worker.evaluator, args=(factory, a.seed, jobs, results), daemon=True)
    evaluator.start()
    counters = {"handled": 0, "malformed": 0, "busy_since": 0.0, "work_us": 0}
    stop = threading.Event()
    started = time.monotonic()

    def now():
        return time.monotonic() - started

    def inbox(kind, decoder):
        def callback(sample):
            try:
                events.put((kind, decoder(sample.payload.to_bytes())), timeout=1.0)
            except wire.Malformed as e:
                counters["malformed"] += 1
                if counters["malformed"] <= 10 or counters["malformed"] % 1000 == 0:
                    log(f"dropped malformed {kind} message: {e}")
            except queue.Full:
                pass

        return callback

    try:
        session = zenoh.open(flags.session_config(a))
    except zenoh.ZError as e:
        log(f"error: cannot open the Zenoh session: {e}")
        stop_worker(jobs, results, evaluator)
        return 1
    subs = [
        session.declare_subscriber(keys.episode, inbox("episode", wire.episode_event)),
        session.declare_subscriber(keys.schedule, inbox("schedule", wire.schedule)),
        session.declare_subscriber(keys.cmd, inbox("command", wire.command)),
    ]
    if not a.skip_eval:
        subs.append(session.declare_subscriber(
            keys.policy, inbox("policy", lambda b: (wire.policy(b, plant.task.n, plant.task.m)[0], b))))

    def on_spec(query):
        payload = query.payload
        try:
            if payload is not None:
                wire.decode(payload.to_bytes(), ["episode"])
        except wire.Malformed as e:
            counters["malformed"] += 1
            log(f"dropped malformed plant/spec query: {e}")
            return
        events.put(("spec", query))

    queryable = session.declare_queryable(keys.spec, on_spec)
    state_pub = session.declare_publisher(keys.plant_state, priority=zenoh.Priority.REAL_TIME, express=True)
    eval_pub = session.declare_publisher(keys.eval)
    hb_pub = session.declare_publisher(keys.heartbeat("plant"))
    token = session.liveliness().declare_token(keys.alive("plant"))

    threads = [
        threading.Thread(target=_heartbeat, args=(stop, hb_pub, counters, events, machine), daemon=True),
        threading.Thread(target=_forward_results, args=(results, events), daemon=True),
    ]
    for t in threads:
        t.start()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if not a.skip_eval:  # a fleet's robots > 0 score nothing: no references to compute
        jobs.put(machine.references_job())
    log(f"up: {plant.task.simulator}, clock {a.clock}, namespace {a.ns}")

    def flush():
        for topic, msg in machine.out:
            (state_pub if topic == "state" else eval_pub).put(wire.encode(msg))
        machine.out.clear()

    _serve(machine, events, counters, stop, now, flush, jobs)
    log(
        f"shutting down: malformed={counters['malformed']} rejected={machine.rejected} "
        f"handled={counters['handled']} work_us={counters['work_us']}"
    )
    stop.set()
    stop_worker(jobs, results, evaluator)
    token.undeclare()
    for s in subs:
        s.undeclare()
    queryable.undeclare()
    session.close()
    return 0


def stop_worker(jobs, results, evaluator):
    """Ends the evaluator: asked, then terminated, then killed; none outlives the plant."""
    jobs.put(None)
    results.put(None)
    evaluator.join(timeout=1.0)
    if evaluator.is_alive():
        evaluator.terminate()
        evaluator.join(timeout=0.5)
    if evaluator.is_alive():
        evaluator.kill()

