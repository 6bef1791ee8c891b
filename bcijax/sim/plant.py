"""Plants: what turns the IK's joint velocities into the next joint state.

A :class:`Plant` is a pure ``init``/``step`` pair with one interface, so that the kinematic plant used
on CPU can be swapped for an MJX physics plant (or, in ``hardware/``, a driver) without touching the
trial code::

    state = plant.init(q0_rad)
    state = plant.step(state, qdot_rad_s, dt_s)
    q_rad = plant.position(state)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax


class Plant(NamedTuple):
    """The plant's pure functions (hashable: use it as a static argument)."""

    init: Callable[[jax.Array], Any]
    step: Callable[[Any, jax.Array, jax.Array], Any]
    position: Callable[[Any], jax.Array]


def _kinematic_step(q: jax.Array, qdot: jax.Array, dt_s: jax.Array) -> jax.Array:
    return q + qdot * dt_s


def _identity(q: jax.Array) -> jax.Array:
    return q


#: Ideal joint-velocity tracking, ``q <- q + qdot dt`` (explicit Euler): how the Jaco2's velocity mode
#: behaves at the control rate. Its state is the joint vector itself.
KINEMATIC = Plant(init=_identity, step=_kinematic_step, position=_identity)
