"""The flags every plant takes (docs/plant-contract.md, "The flags a plant accepts"), checked:
a bad value exits 2 naming the flag, as the Rust nodes do."""

import argparse
import math

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def parser(prog, description):
    """An argparse parser with the contract's flags; a plant adds its own to it."""
    p = argparse.ArgumentParser(prog=prog, description=description)
    z = p.add_argument_group("Zenoh (a handed --zenoh-config is complete; these override it when given)")
    z.add_argument("--connect", default=None, help=f"endpoints to connect to, comma-separated (default {DEFAULT_CONNECT})")
    z.add_argument("--listen", default=None, help="endpoints to listen on, comma-separated (peer mode; default none)")
    z.add_argument("--mode", choices=["client", "peer"], default=None, help="session mode (default client)")
    z.add_argument("--zenoh-config", default=None, help="a Zenoh JSON5 configuration file (the launcher hands one)")
    s = p.add_argument_group("stack")
    s.add_argument("--ns", default="default", help="namespace: keys live under timeless/<ns>/")
    s.add_argument("--clock", choices=["wall", "sim"], default="wall", help="wall clock, or sim time (lockstep)")
    s.add_argument("--seed", type=int, default=0, help="x0 of episode e is drawn from (seed, e); the evaluation set from seed")
    s.add_argument("--dt", type=float, default=None, help="nominal control interval declared in plant/spec (s; default the task's)")
    s.add_argument("--state-rate", type=float, default=1000.0, help="wall clock: plant/state rate (Hz)")
    s.add_argument("--nice", type=int, default=None, help="niceness of the process (-20..19)")
    s.add_argument("--rt-priority", type=int, default=None, help="SCHED_FIFO priority (1..99) where permitted")
    s.add_argument("--robot", type=int, default=None, help="robot i of a fleet: keys under timeless/<ns>/robot/<i>/, x0 from (seed, episode, i)")
    s.add_argument("--skip-eval", action="store_true", help="evaluate no policy and compute no references (a fleet's robots other than 0)")
    return p


def check(p, a):
    """Exits 2 (argparse's usage error) naming the first bad flag."""
    positive = lambda v: v is not None and v > 0 and math.isfinite(v)  # noqa: E731
    if a.dt is not None and not positive(a.dt):
        p.error(f"argument --dt: {a.dt} (must be > 0)")
    if not positive(a.state_rate):
        p.error(f"argument --state-rate: {a.state_rate} (must be > 0)")
    if a.seed < 0:
        p.error("argument --seed: must be >= 0")
    if a.robot is not None and a.robot < 0:
        p.error("argument --robot: must be >= 0")
    if a.nice is not None and not -20 <= a.nice <= 19:
        p.error("argument --nice: must be in -20..19")
    if a.rt_priority is not None and not 1 <= a.rt_priority <= 99:
        p.error("argument --rt-priority: must be in 1..99")


def floats(text, name, p, count=None):
    """A comma-separated list of finite numbers from flag `name`, else exit 2 naming it."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        p.error(f"argument --{name}: {text!r} is not a comma-separated list of numbers")
    if not all(math.isfinite(v) for v in values):
        p.error(f"argument --{name}: every value must be finite")
    if count is not None and len(values) != count:
        p.error(f"argument --{name}: {len(values)} values, expected {count}")
    return values


def session_config(a):
    """The Zenoh configuration: the handed file as it is (the launcher's is complete: the SDK
    adds nothing to it, so a plant of the SDK links exactly as the file says), with the flags
    given on top; without a file, the flags' session with multicast scouting off and the link
    rule the Rust nodes apply (of two peers only the greater id opens their link)."""
    import zenoh

    endpoints = lambda s: "[" + ",".join(f'"{e}"' for e in s.split(",") if e) + "]"  # noqa: E731
    if a.zenoh_config:
        conf = zenoh.Config.from_file(a.zenoh_config)
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/autoconnect_strategy", '{ peer: { to_router: "always", to_peer: "greater-zid" } }')
    if a.mode is not None or not a.zenoh_config:
        conf.insert_json5("mode", f'"{a.mode or "client"}"')
    if a.connect is not None or not a.zenoh_config:
        conf.insert_json5("connect/endpoints", endpoints(a.connect or DEFAULT_CONNECT))
    if a.listen is not None:
        conf.insert_json5("listen/endpoints", endpoints(a.listen))
    return conf
