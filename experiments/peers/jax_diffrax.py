"""The same CT policy-gradient step as `timeless-exp bench`, in JAX + diffrax, for the
benchmark's peer comparison (`timeless-exp bench --peer`).

Reads the problems timeless-exp wrote (A, B, Q, R, the gain K, the batch X0, the horizon T, the
cost weight, the tolerances), and for each computes dJ/dK of
    J(K) = weight * sum_b int_0^T (x_b' Q x_b + u_b' R u_b) dt,  x' = A x + B u,  u = K x,
with diffrax's Dopri5 and PID step control at the same rtol/atol, by its two adjoints
(BacksolveAdjoint: the continuous adjoint, as timeless' "CT adjoint"; RecursiveCheckpointAdjoint:
backpropagation through the solver, as "CT backprop"). Each gradient is jit-compiled once, then
timed `reps` times; prints one JSON object: per problem and adjoint, the median seconds and
the gradient (so timeless-exp checks both compute the same thing).

Pinned requirements: requirements.txt next to this file (CPU only, float64)."""

import json
import statistics
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_platforms", "cpu")

import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402


def gradient_fn(problem, adjoint):
    a, b, q, r = (jnp.asarray(problem[k]) for k in ("a", "b", "q", "r"))
    x0 = jnp.asarray(problem["x0"])
    horizon, weight = problem["horizon"], problem["weight"]
    controller = diffrax.PIDController(rtol=problem["rtol"], atol=problem["atol"])

    def field(t, y, k):
        x, _ = y
        u = k @ x
        return a @ x + b @ u, jnp.sum(x * (q @ x), axis=0) + jnp.sum(u * (r @ u), axis=0)

    def cost(k):
        y0 = (x0, jnp.zeros(x0.shape[1]))
        solution = diffrax.diffeqsolve(
            diffrax.ODETerm(field), diffrax.Dopri5(), 0.0, horizon, None, y0, args=k,
            stepsize_controller=controller, adjoint=adjoint, max_steps=100_000,
        )
        return weight * jnp.sum(solution.ys[1][-1])

    return jax.jit(jax.grad(cost))


def main():
    with open(sys.argv[1]) as f:
        spec = json.load(f)
    out = {"jax": jax.__version__, "diffrax": diffrax.__version__, "problems": []}
    for problem in spec["problems"]:
        k = jnp.asarray(problem["k"])
        row = {"n": problem["n"], "m": problem["m"], "adjoints": {}}
        for name, adjoint in (("backsolve", diffrax.BacksolveAdjoint()),
                              ("recursive_checkpoint", diffrax.RecursiveCheckpointAdjoint())):
            grad = gradient_fn(problem, adjoint)
            g = grad(k).block_until_ready()  # compiles
            times = []
            for _ in range(spec["reps"]):
                start = time.perf_counter()
                g = grad(k).block_until_ready()
                times.append(time.perf_counter() - start)
            row["adjoints"][name] = {"median_seconds": statistics.median(times), "gradient": g.tolist()}
        out["problems"].append(row)
    json.dump(out, sys.stdout)
    print()


main()
