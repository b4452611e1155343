"""timeless-plant-mujoco: the node. Zenoh in, one event loop, Zenoh out; evaluation on a worker
thread so it never stalls the simulation; heartbeat from a thread of its own."""

import argparse
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time

import zenoh

from . import wire, worker
from .keys import Keys
from .machine import PlantMachine

MAX_BUSY_MS = 1000


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="timeless-plant-mujoco",
        description="A MuJoCo cart-pole that keeps timeless' plant contract (docs/plant-contract.md).",
    )
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh endpoints to connect to (comma-separated)")
    p.add_argument("--listen", default="", help="Zenoh endpoints to listen on (comma-separated; peer mode)")
    p.add_argument("--mode", choices=["client", "peer"], default="client", help="Zenoh session mode")
    p.add_argument("--zenoh-config", default=None, help="a Zenoh JSON5 config file (endpoints still apply)")
    p.add_argument("--ns", default="default", help="namespace: keys live under timeless/<ns>/")
    p.add_argument("--clock", choices=["wall", "sim"], default="wall", help="wall clock or sim time (lockstep)")
    p.add_argument("--seed", type=int, default=0, help="x0 of episode e is drawn from (seed, e); the evaluation set from seed")
    p.add_argument("--dt", type=float, default=0.02, help="nominal control interval declared in plant/spec (s)")
    p.add_argument("--state-rate", type=float, default=1000.0, help="wall clock: plant/state rate (Hz)")
    p.add_argument("--nice", type=int, default=None, help="niceness of the process (-20..19)")
    p.add_argument("--rt-priority", type=int, default=None, help="SCHED_FIFO priority (1..99) where permitted")
    p.add_argument("--robot", type=int, default=None,
                   help="robot i of a fleet: keys under timeless/<ns>/robot/<i>/, x0 from (seed, episode, i)")
    p.add_argument("--skip-eval", action="store_true", help="do not evaluate policies (a fleet's robots other than 0)")
    a = p.parse_args(argv)
    if not (a.dt > 0 and a.dt < float("inf")):
        p.error(f"argument --dt: {a.dt} (must be > 0)")
    if not (a.state_rate > 0 and a.state_rate < float("inf")):
        p.error(f"argument --state-rate: {a.state_rate} (must be > 0)")
    if a.seed < 0:
        p.error("argument --seed: must be >= 0")
    if a.robot is not None and a.robot < 0:
        p.error("argument --robot: must be >= 0")
    if a.nice is not None and not -20 <= a.nice <= 19:
        p.error("argument --nice: must be in -20..19")
    if a.rt_priority is not None and not 1 <= a.rt_priority <= 99:
        p.error("argument --rt-priority: must be in 1..99")
    return a


def zenoh_config(a):
    conf = zenoh.Config.from_file(a.zenoh_config) if a.zenoh_config else zenoh.Config()
    endpoints = lambda s: "[" + ",".join(f'"{e}"' for e in s.split(",") if e) + "]"  # noqa: E731
    conf.insert_json5("mode", f'"{a.mode}"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", endpoints(a.connect))
    conf.insert_json5("listen/endpoints", endpoints(a.listen))
    # as the Rust nodes: of two peers only the greater id opens the link (no simultaneous open)
    conf.insert_json5("scouting/gossip/autoconnect_strategy", '{ peer: { to_router: "always", to_peer: "greater-zid" } }')
    return conf


def log(msg):
    print(f"{time.strftime('%H:%M:%S')} {msg}", flush=True)


def main(argv=None):
    a = parse_args(sys.argv[1:] if argv is None else argv)
    if a.nice is not None:
        os.nice(a.nice - os.nice(0))
    if a.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.rt_priority))
        except (PermissionError, OSError) as e:
            log(f"warning: SCHED_FIFO {a.rt_priority} not permitted ({e})")
    clock = "SimTime" if a.clock == "sim" else "WallClock"
    machine = PlantMachine(clock, a.seed, a.dt, a.state_rate, robot=a.robot)
    # a fleet's robot lives under robot/<i>/; the learner's policy stays at the namespace
    keys = Keys(a.ns, a.robot)
    events = queue.Queue(maxsize=10000)
    spawn = multiprocessing.get_context("spawn")
    jobs, results = spawn.Queue(), spawn.Queue()
    evaluator = spawn.Process(target=worker.evaluator, args=(a.seed, jobs, results), daemon=True)
    evaluator.start()
    counters = {"handled": 0, "malformed": 0, "busy_since": 0.0}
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
        session = zenoh.open(zenoh_config(a))
    except zenoh.ZError as e:
        log(f"error: cannot open the Zenoh session (--connect {a.connect}): {e}")
        return 1
    subs = [
        session.declare_subscriber(keys.episode, inbox("episode", wire.episode_event)),
        session.declare_subscriber(keys.schedule, inbox("schedule", wire.schedule)),
        session.declare_subscriber(keys.cmd, inbox("command", wire.command)),
    ]
    if not a.skip_eval:
        subs.append(session.declare_subscriber(
            keys.policy, inbox("policy", lambda b: (wire.policy(b, 4, 1)[0], b))))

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

    def heartbeat():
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
                    }
                )
            )
            stop.wait(0.1)

    def forward_results():
        while True:
            result = results.get()
            if result is None:
                return
            events.put(result)

    threads = [threading.Thread(target=heartbeat, daemon=True), threading.Thread(target=forward_results, daemon=True)]
    for t in threads:
        t.start()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if not a.skip_eval:  # a fleet's robots > 0 score nothing: no references to compute
        jobs.put(machine.references_job())
    log(f"up: mujoco cart-pole, clock {a.clock}, namespace {a.ns}")

    def flush():
        for topic, msg in machine.out:
            (state_pub if topic == "state" else eval_pub).put(wire.encode(msg))
        machine.out.clear()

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
            counters["handled"] += 1
        machine.tick(now())
        flush()
        counters["busy_since"] = 0.0
    log(f"shutting down: malformed={counters['malformed']} rejected={machine.rejected} handled={counters['handled']}")
    stop.set()
    jobs.put(None)
    results.put(None)
    evaluator.join(timeout=1.0)
    if evaluator.is_alive():
        evaluator.terminate()
    token.undeclare()
    for s in subs:
        s.undeclare()
    queryable.undeclare()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
