"""timeless-plant-mujoco: the MuJoCo cart-pole, a plant on the plant SDK (its code is MuJoCo only)."""

import sys

from timeless_plant import run

from .sim import CartPole


def make_plant(_args):
    """The plant (the evaluator process builds its own)."""
    return CartPole()


def main(argv=None):
    return run(
        "timeless-plant-mujoco",
        "A MuJoCo cart-pole that keeps timeless' plant contract (docs/plant-contract.md).",
        make_plant,
        argv=argv,
    )


if __name__ == "__main__":
    sys.exit(main())
