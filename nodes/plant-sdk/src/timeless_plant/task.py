"""The task a plant declares in plant/spec: dimensions, horizon, cost, where episodes start,
bounds. The cost is the stack's one definition (docs/plant-contract.md, "The cost"):
J = ∫₀ᵀ g(x, u) dt, g = eᵀQe + (u − u*)ᵀR(u − u*), e = x − x* except for the coordinates
declared `periodic` (angles), whose e_i is the chord 2 sin((x_i − x*_i)/2); no terminal cost."""

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Task:
    """What plant/spec declares. Matrices are numpy arrays; vectors lists or arrays."""

    simulator: str
    horizon: float
    dt: float
    q: np.ndarray
    r: np.ndarray
    x0_low: list
    x0_high: list
    state_names: list
    control_names: list
    x_star: list = None
    u_star: list = None
    u_max: list = None
    region: list = None
    # Which state coordinates are angles (their cost has no 2π jump); None: none.
    periodic: list = None
    # Rollouts per evaluation (the fixed, seeded set every policy is scored from).
    eval_samples: int = 32
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.q = np.atleast_2d(np.asarray(self.q, dtype=float))
        self.r = np.atleast_2d(np.asarray(self.r, dtype=float))
        n, m = self.n, self.m
        if self.x_star is None:
            self.x_star = [0.0] * n
        if self.u_star is None:
            self.u_star = [0.0] * m
        checks = [
            ("q", self.q.shape, (n, n)),
            ("r", self.r.shape, (m, m)),
            ("x0_high", (len(self.x0_high),), (n,)),
            ("x_star", (len(self.x_star),), (n,)),
            ("u_star", (len(self.u_star),), (m,)),
            ("state_names", (len(self.state_names),), (n,)),
            ("control_names", (len(self.control_names),), (m,)),
        ]
        if self.u_max is not None:
            checks.append(("u_max", (len(self.u_max),), (m,)))
        if self.region is not None:
            checks.append(("region", (len(self.region),), (n,)))
        if self.periodic is not None:
            checks.append(("periodic", (len(self.periodic),), (n,)))
        for name, got, want in checks:
            if got != want:
                raise ValueError(f"Task.{name} has shape {got}, expected {want} (n = {n}, m = {m})")
        if not (self.horizon > 0 and self.dt > 0):
            raise ValueError("Task.horizon and Task.dt must be > 0")

    @property
    def n(self):
        return len(self.x0_low)

    @property
    def m(self):
        return len(self.control_names)

    def clip(self, u):
        """u held inside ±u_max (the plant enforces it)."""
        u = np.asarray(u, dtype=float)
        return u if self.u_max is None else np.clip(u, -np.asarray(self.u_max), np.asarray(self.u_max))

    def stage_cost(self, x, u):
        """g(x, u) for one state or a batch (rows)."""
        dx = np.asarray(x, dtype=float) - np.asarray(self.x_star)
        if self.periodic is not None and any(self.periodic):
            dx = np.where(np.asarray(self.periodic, dtype=bool), 2.0 * np.sin(0.5 * dx), dx)
        du = np.asarray(u, dtype=float) - np.asarray(self.u_star)
        return np.einsum("...i,ij,...j->...", dx, self.q, dx) + np.einsum("...i,ij,...j->...", du, self.r, du)

    def distance(self, x):
        """|x − x*| per component (rows of a batch), an angle's on the circle (≤ π)."""
        d = np.asarray(x, dtype=float) - np.asarray(self.x_star)
        if self.periodic is not None and any(self.periodic):
            wrapped = np.abs((d + np.pi) % (2 * np.pi) - np.pi)
            d = np.where(np.asarray(self.periodic, dtype=bool), wrapped, d)
        return np.abs(d)

    def evaluation_set(self, seed):
        """The fixed, seeded initial states every policy is evaluated from."""
        rng = np.random.default_rng([seed, 0x6576616C])
        return rng.uniform(self.x0_low, self.x0_high, size=(self.eval_samples, self.n))

    def episode_x0(self, seed, episode, robot=None):
        """x0 of (seed, episode): a retried attempt starts from the same state; a fleet's
        robot i > 0 draws its own, from (seed, episode, i)."""
        key = [seed, episode] if not robot else [seed, episode, robot]
        return np.random.default_rng(key).uniform(self.x0_low, self.x0_high)

    def spec(self, header, clock, robot=None):
        """The plant/spec reply."""
        floats = lambda v: [float(x) for x in v]  # noqa: E731
        return {
            "header": header,
            "n": self.n,
            "m": self.m,
            "horizon": float(self.horizon),
            "q": floats(self.q.flatten(order="F")),
            "r": floats(self.r.flatten(order="F")),
            "x_star": floats(self.x_star),
            "u_star": floats(self.u_star),
            "x0": {"Uniform": {"low": floats(self.x0_low), "high": floats(self.x0_high)}},
            "dt": float(self.dt),
            "simulator": self.simulator,
            "mode": clock,
            "state_names": list(self.state_names),
            "control_names": list(self.control_names),
            "u_max": None if self.u_max is None else floats(self.u_max),
            "region": None if self.region is None else floats(self.region),
            **({} if robot is None else {"robot": robot}),
            **({} if not self.periodic or not any(self.periodic) else {"periodic": [bool(p) for p in self.periodic]}),
        }
