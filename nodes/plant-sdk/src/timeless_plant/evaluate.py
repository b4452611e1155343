"""The evaluation duty: the true cost of a policy applied continuously (at every `eval_step`)
and noise-free from the task's fixed, seeded starts, and the references it is judged against."""

import math

import numpy as np

from .plant import OdePlant


def rollouts(make_plant, law, x0s, pool=None):
    """(mean J, max |x − x*| per component) of `law(t, x) -> u` from every start in x0s; J is
    +∞ when a rollout diverges. The cost is the trapezoid on the state with the held control.
    `pool`, a list kept between calls, holds the plants made (a Gymnasium environment takes
    milliseconds to make: one per start per evaluation added up to a stalled machine)."""
    pool = [] if pool is None else pool
    if not pool:
        pool.append(make_plant())
    plant = pool[0]
    # An OdePlant rolls every start at once as one batch; any other plant one copy per start.
    batched = isinstance(plant, OdePlant)
    while not batched and len(pool) < 1 + len(x0s):
        pool.append(make_plant())
    task = plant.task
    step = plant.eval_step
    steps = int(round(task.horizon / step))
    if batched:
        plant.reset(np.array(x0s, dtype=float))
    else:
        sims = pool[1 : 1 + len(x0s)]
        for sim, x0 in zip(sims, x0s):
            sim.reset(x0)
    cost = np.zeros(len(x0s))
    worst = np.zeros(task.n)
    with np.errstate(all="ignore"):
        for k in range(steps):
            t = k * step
            if batched:
                x = plant.x
                plant.u = task.clip(np.stack([law(t, row) for row in x]))
                u = plant.u
                plant.advance(step)
                x1 = plant.x
            else:
                x = np.array([sim.state() for sim in sims])
                u = task.clip(np.stack([law(t, row) for row in x]))
                for sim, ui in zip(sims, u):
                    sim.u = ui
                    sim.advance(step)
                x1 = np.array([sim.state() for sim in sims])
            cost += 0.5 * (plant.stage_cost(x, u) + plant.stage_cost(x1, u)) * step
            worst = np.maximum(worst, np.max(task.distance(x1), axis=0))
            if not np.all(np.isfinite(x1)):
                return math.inf, None
    total = float(np.mean(cost))
    if not math.isfinite(total):
        return math.inf, None
    return total, [float(w) for w in worst]


def linearisation(plant, eps=1e-6):
    """(A, B) of ẋ = f(x, u) at (x*, u*) by central differences of `derivative_at`."""
    task = plant.task
    x0, u0 = np.asarray(task.x_star, dtype=float), np.asarray(task.u_star, dtype=float)
    a = np.zeros((task.n, task.n))
    b = np.zeros((task.n, task.m))
    for i in range(task.n):
        d = np.zeros(task.n)
        d[i] = eps
        a[:, i] = (plant.derivative_at(x0 + d, u0) - plant.derivative_at(x0 - d, u0)) / (2 * eps)
    for j in range(task.m):
        d = np.zeros(task.m)
        d[j] = eps
        b[:, j] = (plant.derivative_at(x0, u0 + d) - plant.derivative_at(x0, u0 - d)) / (2 * eps)
    return a, b


def lqr_gain(a, b, q, r):
    """The infinite-horizon LQR gain K (u − u* = K(x − x*)) from the stable invariant subspace
    of the Hamiltonian matrix (the continuous algebraic Riccati equation)."""
    n = a.shape[0]
    r_inv = np.linalg.inv(r)
    ham = np.block([[a, -b @ r_inv @ b.T], [-q, -a.T]])
    values, vectors = np.linalg.eig(ham)
    stable = vectors[:, values.real < 0]
    p = np.real(stable[n:, :] @ np.linalg.inv(stable[:n, :]))
    return -r_inv @ b.T @ p


def references(make_plant, x0s, pool=None):
    """(zero_cost, reference_cost): J of u = u* held, and J of the LQR gain of the plant's true
    linearisation at the set point (docs/plant-contract.md, "Evaluation duty")."""
    plant = make_plant()
    task = plant.task
    u_star, x_star = np.asarray(task.u_star, dtype=float), np.asarray(task.x_star, dtype=float)
    zero, _ = rollouts(make_plant, lambda t, x: u_star, x0s, pool)
    k = lqr_gain(*linearisation(plant), task.q, task.r)
    reference, _ = rollouts(make_plant, lambda t, x: u_star + k @ (x - x_star), x0s, pool)
    return zero, reference
