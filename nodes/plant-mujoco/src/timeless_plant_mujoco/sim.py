"""The MuJoCo cart-pole: the task it declares, stepping, evaluation and its reference cost."""

import math
from importlib import resources

import mujoco
import numpy as np

# The task, the same as the Rust cart-pole's (core/src/plants/cartpole.rs).
HORIZON = 3.0
DT = 0.02
Q = np.diag([1.0, 10.0, 0.1, 0.1])
R = np.array([[0.1]])
X0_LOW = [-0.1] * 4
X0_HIGH = [0.1] * 4
U_MAX = 30.0
REGION = [2.4, 0.5, 5.0, 5.0]
STATE_NAMES = ["cart_position", "pole_angle", "cart_velocity", "pole_angular_velocity"]
CONTROL_NAMES = ["force"]
EVAL_SAMPLES = 32


def load_model():
    """The bundled MJCF model."""
    xml = resources.files(__package__).joinpath("cartpole.xml").read_text()
    return mujoco.MjModel.from_xml_string(xml)


def stage_cost(x, u):
    """g(x, u) = xᵀQx + uᵀRu (the set point is the origin)."""
    return float(x @ Q @ x + u @ R @ u)


class CartPole:
    """One simulated cart-pole: x = (p, θ, ṗ, θ̇), u = (force), zero-order hold between commands."""

    def __init__(self, model=None):
        self.model = model or load_model()
        self.data = mujoco.MjData(self.model)
        self.timestep = self.model.opt.timestep

    def reset(self, x0):
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = x0[:2]
        self.data.qvel[:] = x0[2:]
        self.data.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_control(self, u):
        self.data.ctrl[0] = min(max(float(u[0]), -U_MAX), U_MAX)

    def advance(self, h):
        """Advances h seconds holding the control: whole 1 ms steps, then one shorter step."""
        if not h > 0.0:
            return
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

    def control(self):
        return [float(self.data.ctrl[0])]

    def derivative(self):
        """ẋ = (qvel, qacc) at the current state and control."""
        return [float(v) for v in self.data.qvel] + [float(v) for v in self.data.qacc]


def evaluation_set(seed):
    """The fixed, seeded initial states every policy is evaluated from."""
    rng = np.random.default_rng([seed, 0x6576616C])
    return rng.uniform(X0_LOW, X0_HIGH, size=(EVAL_SAMPLES, 4))


def evaluate(law, x0s, model):
    """Mean cost over noise-free rollouts of `law(t, x)` applied at every 1 ms MuJoCo step
    (continuous application up to the simulator's own step), and max |x_i| over them."""
    sims = [CartPole(model) for _ in x0s]
    for sim, x0 in zip(sims, x0s):
        sim.reset(x0)
    steps = int(round(HORIZON / model.opt.timestep))
    cost = np.zeros(len(sims))
    worst = np.zeros(4)
    for k in range(steps):
        t = k * model.opt.timestep
        for i, sim in enumerate(sims):
            x = np.array(sim.state())
            u = np.clip(law(t, x), -U_MAX, U_MAX)
            sim.data.ctrl[0] = u[0]
            mujoco.mj_step(model, sim.data)
            x1 = np.array(sim.state())
            # Trapezoid on the state, the held control over the step.
            cost[i] += 0.5 * (stage_cost(x, u) + stage_cost(x1, u)) * model.opt.timestep
            worst = np.maximum(worst, np.abs(x1))
    total = float(np.mean(cost))
    if not math.isfinite(total):
        return math.inf, None
    return total, [float(w) for w in worst]


def linearisation(model):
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


def lqr_gain(a, b):
    """The infinite-horizon LQR gain K (u = Kx) from the stable invariant subspace of the
    Hamiltonian matrix (the continuous algebraic Riccati equation)."""
    n = a.shape[0]
    r_inv = np.linalg.inv(R)
    ham = np.block([[a, -b @ r_inv @ b.T], [-Q, -a.T]])
    values, vectors = np.linalg.eig(ham)
    stable = vectors[:, values.real < 0]
    p = np.real(stable[n:, :] @ np.linalg.inv(stable[:n, :]))
    return -r_inv @ b.T @ p


def references(x0s, model):
    """J(u = 0) and the cost of the LQR gain of the linearisation, both on MuJoCo."""
    zero, _ = evaluate(lambda t, x: np.zeros(1), x0s, model)
    k = lqr_gain(*linearisation(model))
    reference, _ = evaluate(lambda t, x: k @ x, x0s, model)
    return zero, reference
