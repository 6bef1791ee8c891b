"""Closed-loop simulation: plants and the pick-and-place trial."""

from bcijax.sim.plant import KINEMATIC, Plant

__all__ = ["KINEMATIC", "Plant"]
