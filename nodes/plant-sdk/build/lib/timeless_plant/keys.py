"""The stack's key expressions, from the key table timeless-msgs writes (keys.json): the Python
side spells no key of its own. Regenerate keys.json with
`cargo run --release -p timeless-msgs --example key_table`."""

import json
from importlib import resources

TABLE = json.loads(resources.files(__package__).joinpath("keys.json").read_text())


class Keys:
    """Every key of namespace `ns`, for fleet robot `robot` (None: the stack's one robot)."""

    def __init__(self, ns, robot=None):
        self.stack = TABLE["stack_root"].format(ns=ns)
        self.root = self.stack if robot is None else TABLE["robot_root"].format(ns=ns, robot=robot)

    def __getattr__(self, name):
        entry = TABLE["keys"].get(name)
        if entry is None:
            raise AttributeError(f"no key `{name}` in the key table")
        return f"{self.root if entry['per_robot'] else self.stack}/{entry['suffix']}"

    def heartbeat(self, node):
        return f"{self.root}/" + TABLE["per_node"]["heartbeat"].format(node=node)

    def alive(self, node):
        return f"{self.root}/" + TABLE["per_node"]["alive"].format(node=node)
