"""The MuJoCo cart-pole on the plant SDK: its task, and MuJoCo behind the SDK's Plant."""

import math
from importlib import resources

import mujoco
import numpy as np

from timeless_plant import Plant, Task
from timeless_plant.evaluate import lqr_gain, rollouts


def task():
    """The task, the same as the Rust cart-pole's (core/src/sim/plants/cartpole.rs)."""
    return Task(
        simulator="mujoco-cartpole",
        horizon=3.0,
        dt=0.02,
        q=np.diag([1.0, 10.0, 0.1, 0.1]),
        r=np.array([[0.1]]),
        x0_low=[-0.1] * 4,
        x0_high=[0.1] * 4,
        state_names=["cart_position", "pole_angle", "cart_velocity", "pole_angular_velocity"],
        control_names=["force"],
        u_max=[30.0],
        region=[2.4, 0.5, 5.0, 5.0],
    )


def load_model():
    """The bundled MJCF model."""
    xml = resources.files(__package__).joinpath("cartpole.xml").read_text()
    return mujoco.MjModel.from_xml_string(xml)


class CartPole(Plant):
    """One simulated cart-pole: x = (p, θ, ṗ, θ̇), u = (force), zero-order hold between commands;
    evaluated at MuJoCo's own 1 ms step."""

    def __init__(self, model=None):
        super().__init__(task())
        self.model = model or load_model()
        self.data = mujoco.MjData(self.model)
        self.scratch = mujoco.MjData(self.model)
        self.timestep = self.model.opt.timestep
        self.eval_step = self.timestep

    def reset(self, x0):
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = x0[:2]
        self.data.qvel[:] = x0[2:]
        self.set_control([0.0])
        mujoco.mj_forward(self.model, self.data)

    def set_control(self, u):
        super().set_control(u)
        self.data.ctrl[0] = float(self.u[0])

    def advance(self, h):
        """Advances h seconds holding the control: whole 1 ms steps, then one shorter step."""
        if not h > 0.0:
            return
        self.data.ctrl[0] = float(self.u[0])
        steps = int(math.floor(h / self.timestep + 1e-9))
        for _ in range(steps):
            mujoco.mj_step(self.model, self.data)
        rest = h - steps * self.timestep
        if rest > 1e-12:
            self.model.opt.timestep = rest
            mujoco.mj_step(self.model, self.data)
            self.model.opt.timestep = self.timestep
        mujoco.mj_forward(self.model, self.data)

    def state(self):
        return [float(v) for v in self.data.qpos] + [float(v) for v in self.data.qvel]

    def derivative(self):
        """ẋ = (qvel, qacc) at the current state and control."""
        return [float(v) for v in self.data.qvel] + [float(v) for v in self.data.qacc]

    def derivative_at(self, x, u):
        d = self.scratch
        d.qpos[:], d.qvel[:], d.ctrl[:] = x[:2], x[2:], self.task.clip(u)
        mujoco.mj_forward(self.model, d)
        return np.concatenate([d.qvel, d.qacc])

    def references(self, x0s):
        """J(u = 0), and the cost of the LQR gain of MuJoCo's own linearisation."""
        make, pool = (lambda: CartPole(self.model)), []
        zero, _ = rollouts(make, lambda t, x: np.zeros(1), x0s, pool)
        k = lqr_gain(*linearisation(), self.task.q, self.task.r)
        reference, _ = rollouts(make, lambda t, x: k @ x, x0s, pool)
        return zero, reference


def linearisation():
    """(A, B) of ẋ = f(x, u) at the upright set point from MuJoCo's finite-difference
    transition Jacobians (mjd_transitionFD, which needs an Euler-family integrator: a copy
    of the model steps with semi-implicit Euler): A = (A_d − I)/h, B = B_d/h for the 1 ms step."""
    model = load_model()
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    mujoco.mj_forward(model, data)
    nx, nu = 2 * model.nv, model.nu
    a_d = np.zeros((nx, nx))
    b_d = np.zeros((nx, nu))
    mujoco.mjd_transitionFD(model, data, 1e-6, True, a_d, b_d, None, None)
    h = model.opt.timestep
    return (a_d - np.eye(nx)) / h, b_d / h
