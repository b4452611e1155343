"""timeless-plant-gym: any Gymnasium environment with Box spaces as a timeless plant.

x is the environment's physical state, not its observation: MuJoCo environments' qpos ⊕ qvel,
classic control's `state`. Each interval is integrated exactly as long as the stack holds the
command: MuJoCo environments in whole steps of their model's timestep and one shorter step,
classic control ones (Pendulum) by setting their `dt` for the step. The task (cost, starts,
horizon) is the launch file's: `q`, `r` (diagonals), `x_star`, `x0_low`/`x0_high`; with
`cost = "reward"` the plant scores policies by the environment's reward instead (the learner
still trains on q and r, the only cost the wire carries)."""

import math
import sys

import numpy as np

from . import flags
from .node import run
from .plant import Plant
from .task import Task


def add_arguments(p):
    g = p.add_argument_group("the Gymnasium environment and its task")
    g.add_argument("--env", required=True, help="a Gymnasium environment id with Box observation and action spaces (Pendulum-v1, InvertedPendulum-v5, ...)")
    g.add_argument("--q", default=None, help="state cost Q's diagonal, comma-separated (n; default all 1)")
    g.add_argument("--r", default=None, help="control cost R's diagonal, comma-separated (m; default all 0.1)")
    g.add_argument("--x-star", default=None, help="the goal state, comma-separated (n; default 0)")
    g.add_argument("--x0-low", default=None, help="episode starts' lower bounds (n; default -0.1 each)")
    g.add_argument("--x0-high", default=None, help="episode starts' upper bounds (n; default 0.1 each)")
    g.add_argument("--horizon", type=float, default=3.0, help="episode horizon T (s)")
    g.add_argument("--region", default=None, help="the task's operating region |x - x*| per component (n; default none)")
    g.add_argument("--cost", choices=["quadratic", "reward"], default="quadratic",
                   help="what eval_cost and reference_cost measure: the task's quadratic g (default), or the environment's "
                        "reward as a cost, -reward per second of its own step (the learner still trains on q and r)")


class GymPlant(Plant):
    """A Gymnasium environment behind the SDK's Plant."""

    def __init__(self, env_id, task_of, reward_cost=False):
        import gymnasium

        try:
            self.env = gymnasium.make(env_id).unwrapped
        except gymnasium.error.Error as e:
            raise ValueError(f"--env {env_id}: {e}") from None
        self.env.reset(seed=0)
        space = self.env.action_space
        if not isinstance(space, gymnasium.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"--env {env_id}: its action space is {space}, not a one-dimensional Box")
        self.mujoco = hasattr(self.env, "model") and hasattr(self.env, "set_state")
        if self.mujoco:
            self.timestep = float(self.env.model.opt.timestep)
            n = self.env.model.nq + self.env.model.nv
        elif hasattr(self.env, "state") and hasattr(self.env, "dt"):
            self.timestep = float(self.env.dt)
            n = len(np.atleast_1d(self.env.state))
        else:
            raise ValueError(f"--env {env_id}: neither a MuJoCo environment nor classic control with a settable `dt`")
        super().__init__(task_of(env_id, n, space))
        self.eval_step = min(self.timestep, 0.005)
        self.reward_cost = reward_cost
        self.nominal_step = float(getattr(self.env, "dt", self.timestep))

    def reset(self, x0):
        self.set_x(np.asarray(x0, dtype=float))
        self.set_control(self.task.u_star)

    def set_x(self, x):
        if self.mujoco:
            nq = self.env.model.nq
            self.env.set_state(x[:nq], x[nq:])
        else:
            self.env.state = np.array(x, dtype=float)

    def advance(self, h):
        if not h > 0.0:
            return
        action = np.asarray(self.u, dtype=np.float32)
        if self.mujoco:
            model = self.env.model
            steps = int(math.floor(h / self.timestep + 1e-9))
            if steps:
                self.env.do_simulation(action, steps)
            rest = h - steps * self.timestep
            if rest > 1e-12:
                model.opt.timestep = rest
                self.env.do_simulation(action, 1)
                model.opt.timestep = self.timestep
        else:
            # classic control integrates one step of its `dt`: set it to the interval
            self.env.dt = h
            self.env.step(action)
            self.env.dt = self.timestep

    def state(self):
        if self.mujoco:
            return [float(v) for v in self.env.data.qpos] + [float(v) for v in self.env.data.qvel]
        return [float(v) for v in self.env.state]

    def derivative_at(self, x, u, h=1e-6):
        """f(x, u) by a forward difference over a step of h (the environments expose no ẋ)."""
        saved, saved_u = np.array(self.state()), self.u
        self.set_x(np.asarray(x, dtype=float))
        self.u = self.task.clip(u)
        self.advance(h)
        xdot = (np.array(self.state()) - np.asarray(x, dtype=float)) / h
        self.set_x(saved)
        self.u = saved_u
        return xdot


    def stage_cost(self, x, u):
        """The quadratic g, or −reward per second of the environment's own step: the reward of
        one step from x holding u, each row of a batch (the step is undone)."""
        if not self.reward_cost:
            return super().stage_cost(x, u)
        xs, us = np.atleast_2d(x), np.atleast_2d(u)
        saved, saved_u = np.array(self.state()), self.u
        costs = []
        for xi, ui in zip(xs, us):
            self.set_x(xi)
            reward = self.env.step(np.asarray(self.task.clip(ui), dtype=np.float32))[1]
            costs.append(-float(reward) / self.nominal_step)
        self.set_x(saved)
        self.u = saved_u
        return np.array(costs) if np.ndim(x) == 2 else costs[0]


def make_plant(args):
    """The environment of --env with the launch file's task."""
    p = flags.parser("timeless-plant-gym", "")

    def task_of(env_id, n, space):
        m = space.shape[0]
        vec = lambda text, name, default: flags.floats(text, name, p, n if name not in ("r",) else m) if text else default  # noqa: E731
        names = [f"x{i}" for i in range(n)]
        return Task(
            simulator=f"gym:{env_id}",
            horizon=args.horizon,
            dt=args.dt or 0.02,
            q=np.diag(vec(args.q, "q", [1.0] * n)),
            r=np.diag(vec(args.r, "r", [0.1] * m)),
            x0_low=vec(args.x0_low, "x0-low", [-0.1] * n),
            x0_high=vec(args.x0_high, "x0-high", [0.1] * n),
            x_star=vec(args.x_star, "x-star", [0.0] * n),
            state_names=names,
            control_names=[f"u{j}" for j in range(m)],
            u_max=[float(v) for v in space.high],
            region=vec(args.region, "region", None),
        )

    return GymPlant(args.env, task_of, reward_cost=args.cost == "reward")


def main(argv=None):
    return run("timeless-plant-gym", __doc__.splitlines()[0], make_plant, add_arguments, argv)


if __name__ == "__main__":
    sys.exit(main())
