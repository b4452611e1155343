"""timeless' Python plant SDK: write the physics and the task, get the plant contract.

    from timeless_plant import OdePlant, Task, run

See docs/plant-contract.md ("Your first plant") and timeless_plant/examples/pendulum.py."""

from .node import run
from .plant import OdePlant, Plant
from .task import Task

__all__ = ["OdePlant", "Plant", "Task", "run"]
