"""What a plant author writes: a simulator behind five methods, or only the derivatives.

A `Plant` holds one simulated system. The SDK calls `reset(x0)` at each episode, `set_control(u)`
when a command arrives (clipped to u_max), `advance(h)` to move h seconds holding the control,
`state()` and `derivative()` for plant/state, and `derivative_at(x, u)` to linearise the task
for its reference. An `OdePlant` needs only `derivatives(x, u)`: the SDK integrates it."""

import math

import numpy as np


class Plant:
    """One simulated system of `task`. Subclasses implement reset, advance, state and
    derivative_at; `eval_step` is the step of the evaluation's rollouts (the policy is applied
    at every one, "continuous application up to the simulator's own step")."""

    eval_step = 1e-3

    def __init__(self, task):
        self.task = task
        self.u = np.array(task.u_star, dtype=float)

    def reset(self, x0):
        """Puts the system in state x0 (n) with the control at u*."""
        raise NotImplementedError

    def set_control(self, u):
        """Holds u (clipped to ±u_max) from now on."""
        self.u = self.task.clip(u)

    def advance(self, h):
        """Moves h ≥ 0 seconds with the held control."""
        raise NotImplementedError

    def state(self):
        """x (n), a list of floats."""
        raise NotImplementedError

    def control(self):
        """The control being applied (m)."""
        return [float(v) for v in self.u]

    def derivative(self):
        """ẋ = f(x, u) at the current state and control."""
        return [float(v) for v in self.derivative_at(np.array(self.state()), self.u)]

    def derivative_at(self, x, u):
        """f(x, u) at any state and control (for the linearisation)."""
        raise NotImplementedError

    def stage_cost(self, x, u):
        """What the evaluation integrates, for a state or a batch (rows): the task's quadratic
        g unless the plant scores otherwise (a Gymnasium environment's reward)."""
        return self.task.stage_cost(x, u)


class OdePlant(Plant):
    """A plant given by ẋ = f(x, u) alone: write `derivatives(x, u)` with numpy on x[..., i]
    so that it also works on a batch of states (the evaluation rolls all its starts at once).
    Integrated with classic Runge-Kutta 4, in steps of at most `max_step` seconds."""

    max_step = 1e-3

    def derivatives(self, x, u):
        """ẋ for state(s) x (n or B×n) and control(s) u (m or B×m)."""
        raise NotImplementedError

    def reset(self, x0):
        self.x = np.array(x0, dtype=float)
        self.u = np.array(self.task.u_star, dtype=float)

    def advance(self, h):
        self.x = rk4(self.derivatives, self.x, self.u, h, self.max_step)

    def state(self):
        return [float(v) for v in self.x]

    def derivative_at(self, x, u):
        return np.asarray(self.derivatives(np.asarray(x, dtype=float), np.asarray(u, dtype=float)), dtype=float)


def rk4(f, x, u, h, max_step):
    """x after h seconds of ẋ = f(x, u) with u held, in equal RK4 steps of at most max_step."""
    if not h > 0.0:
        return x
    steps = max(1, int(math.ceil(h / max_step - 1e-9)))
    s = h / steps
    for _ in range(steps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * s * k1, u)
        k3 = f(x + 0.5 * s * k2, u)
        k4 = f(x + s * k3, u)
        x = x + (s / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x
