"""A MuJoCo cart-pole behind timeless' plant contract (docs/plant-contract.md)."""
