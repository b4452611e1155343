"""A plant in 60 lines: a torque-limited pendulum balanced near upright.

θ is the angle from upright (θ = 0 up), ω its rate; a point mass m on a massless rod of length
l with viscous friction b:  m l² ω̇ = m g l sin θ − b ω + u,  |u| ≤ u_max.
Run it under the stack with `command = "timeless-plant-pendulum"` in a launch file's [plant]."""

import sys

import numpy as np

from timeless_plant import OdePlant, Task, run

G, MASS, LENGTH, FRICTION = 9.81, 1.0, 1.0, 0.1


def add_arguments(parser):
    parser.add_argument("--u-max", type=float, default=5.0, help="torque limit (N·m)")


class Pendulum(OdePlant):
    """ẋ = f(x, u) for x = (θ, ω), u = (torque); written on x[..., i] so a batch works too."""

    def derivatives(self, x, u):
        theta, omega = x[..., 0], x[..., 1]
        torque = u[..., 0]
        alpha = (MASS * G * LENGTH * np.sin(theta) - FRICTION * omega + torque) / (MASS * LENGTH**2)
        return np.stack([omega, alpha], axis=-1)


def make_plant(args):
    """The plant and its task (what plant/spec declares)."""
    task = Task(
        simulator="python-pendulum",
        horizon=3.0,
        dt=0.02,
        q=np.diag([10.0, 1.0]),
        r=np.array([[0.1]]),
        x0_low=[-0.3, -0.3],
        x0_high=[0.3, 0.3],
        state_names=["angle", "angular_velocity"],
        control_names=["torque"],
        u_max=[args.u_max],
        region=[1.0, 8.0],
    )
    return Pendulum(task)


def main(argv=None):
    return run("timeless-plant-pendulum", __doc__.splitlines()[0], make_plant, add_arguments, argv)


if __name__ == "__main__":
    sys.exit(main())
