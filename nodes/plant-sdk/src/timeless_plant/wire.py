"""The wire format of docs/plant-contract.md: CBOR maps, checked on decode."""

import math
import time

import cbor2
import numpy as np

SCHEMA_VERSION = 3


class Malformed(ValueError):
    """A payload that does not decode to the message expected."""


def header(seq, sim_time):
    return {"schema": SCHEMA_VERSION, "seq": seq, "sim_time": float(sim_time), "wall_time_ns": time.time_ns()}


def encode(msg):
    return cbor2.dumps(msg)


def _floats(value, field, length=None):
    if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise Malformed(f"{field} must be a list of numbers")
    values = [float(v) for v in value]
    if not all(math.isfinite(v) for v in values):
        raise Malformed(f"non-finite value in {field}")
    if length is not None and len(values) != length:
        raise Malformed(f"{field} has {len(values)} entries, expected {length}")
    return values


def _uint(msg, field):
    v = msg.get(field)
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise Malformed(f"{field} must be an unsigned integer")
    return v


def _number(msg, field):
    v = msg.get(field)
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise Malformed(f"{field} must be a finite number")
    return float(v)


def decode(payload, required):
    """The CBOR map of `payload`, with its header's schema checked and `required` keys present."""
    try:
        msg = cbor2.loads(payload)
    except Exception as e:  # cbor2 raises several types on garbage
        raise Malformed(f"not CBOR: {e}") from None
    if not isinstance(msg, dict):
        raise Malformed("not a CBOR map")
    head = msg.get("header")
    if not isinstance(head, dict) or head.get("schema") != SCHEMA_VERSION:
        raise Malformed(f"missing header or schema other than {SCHEMA_VERSION}")
    for key in required:
        if key not in msg:
            raise Malformed(f"missing field {key}")
    return msg


def episode_event(payload):
    msg = decode(payload, ["episode", "attempt", "kind", "policy_version"])
    if msg["kind"] not in ("Start", "End", "Shutdown"):
        raise Malformed("kind must be Start, End or Shutdown")
    return _uint(msg, "episode"), _uint(msg, "attempt"), msg["kind"], _uint(msg, "policy_version")


def schedule(payload):
    msg = decode(payload, ["episode", "attempt", "due"])
    due = msg["due"]
    if not isinstance(due, list):
        raise Malformed("due must be a list")
    out = []
    for d in due:
        if not isinstance(d, dict):
            raise Malformed("a due sample must be a map")
        item = (_uint(d, "index"), _number(d, "sample_at"), _number(d, "deliver_at"))
        if not (item[1] >= 0.0 and item[2] >= item[1]):
            raise Malformed("a due sample must have 0 <= sample_at <= deliver_at")
        out.append(item)
    for a, b in zip(out, out[1:]):
        if not (a[0] < b[0] and a[2] <= b[2]):
            raise Malformed("due samples must be in index and time order")
    return _uint(msg, "episode"), _uint(msg, "attempt"), out


def command(payload):
    msg = decode(payload, ["episode", "attempt", "obs_seq", "t", "u"])
    obs_seq = msg["obs_seq"]
    if obs_seq is not None and (not isinstance(obs_seq, int) or obs_seq < 0):
        raise Malformed("obs_seq must be null or an unsigned integer")
    _number(msg, "t")
    return _uint(msg, "episode"), _uint(msg, "attempt"), obs_seq, _floats(msg["u"], "u")


def policy(payload, n, m):
    """(version, law(t, x) -> u) of a PolicyMsg for a plant of dimensions (n, m)."""
    msg = decode(payload, ["version", "kind", "params", "exploration_std"])
    params = _floats(msg["params"], "params")
    kind = msg["kind"]
    if not isinstance(kind, dict) or len(kind) != 1:
        raise Malformed("kind must be a one-entry map")
    (name, shape), = kind.items()
    if not isinstance(shape, dict) or shape.get("n") != n or shape.get("m") != m:
        raise Malformed(f"policy is not for (n, m) = ({n}, {m})")
    p = np.array(params)
    if name == "Linear":
        bias = bool(shape.get("bias"))
        need = m * n + (m if bias else 0)
        if len(p) != need:
            raise Malformed(f"policy has {len(p)} parameters, its kind needs {need}")
        k = p[: m * n].reshape((n, m)).T
        k0 = p[m * n :] if bias else np.zeros(m)
        law = lambda t, x: k @ x + k0  # noqa: E731
    elif name == "Mlp":
        h = shape.get("hidden")
        horizon = shape.get("horizon")
        if horizon is not None and (not isinstance(horizon, (int, float)) or not 0 < horizon < float("inf")):
            raise Malformed("mlp horizon must be finite and > 0")
        # With `periodic`, each angle θ is read as (sin θ, cos θ) in place: W1 has n + (angles) columns.
        periodic = shape.get("periodic")
        if periodic is not None and (
            not isinstance(periodic, list) or len(periodic) != n or not all(isinstance(a, bool) for a in periodic)
        ):
            raise Malformed(f"mlp periodic must have n = {n} booleans")
        angles = [bool(a) for a in periodic] if periodic is not None else [False] * n
        nf = n + sum(angles)
        extra = h if horizon is not None and isinstance(h, int) else 0
        if not isinstance(h, int) or h < 1 or len(p) != h * nf + h + m * h + m + extra:
            raise Malformed("mlp parameters do not fit its shape")
        w1 = p[: h * nf].reshape((nf, h)).T
        b1 = p[h * nf : h * nf + h]
        w2 = p[h * nf + h : h * nf + h + m * h].reshape((h, m)).T
        b2 = p[h * nf + h + m * h : h * nf + h + m * h + m]
        # With a horizon T, time is an input: w_t follows b2.
        wt = p[h * nf + h + m * h + m :] if horizon is not None else np.zeros(h)
        scale = 1.0 / horizon if horizon is not None else 0.0

        def features(x):
            if not any(angles):
                return x
            return np.concatenate([[np.sin(v), np.cos(v)] if a else [v] for v, a in zip(x, angles)])

        u_max = shape.get("u_max")
        if u_max is not None:
            u_max = np.array(_floats(u_max, "u_max", m))
            if not np.all(u_max > 0):
                raise Malformed("mlp u_max must be > 0")
            law = lambda t, x: u_max * np.tanh(w2 @ np.tanh(w1 @ features(x) + wt * (t * scale) + b1) + b2)  # noqa: E731
        else:
            law = lambda t, x: w2 @ np.tanh(w1 @ features(x) + wt * (t * scale) + b1) + b2  # noqa: E731
    elif name == "TimeVaryingLinear":
        knots = _floats(shape.get("knots"), "knots")
        if not knots or any(b <= a for a, b in zip(knots, knots[1:])) or len(p) != len(knots) * m * n:
            raise Malformed("knots must be increasing and match the parameters")
        gains = [p[i * m * n : (i + 1) * m * n].reshape((n, m)).T for i in range(len(knots))]
        knots_a = np.array(knots)

        def law(t, x):
            i = int(np.clip(np.searchsorted(knots_a, t, side="right") - 1, 0, len(knots) - 1))
            if i + 1 >= len(knots) or t <= knots[0]:
                return gains[i] @ x
            w = (t - knots[i]) / (knots[i + 1] - knots[i])
            return (1 - w) * (gains[i] @ x) + w * (gains[i + 1] @ x)
    else:
        raise Malformed(f"unknown policy kind {name}")
    return _uint(msg, "version"), law
