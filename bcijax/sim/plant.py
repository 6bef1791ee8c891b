"""Plants: what turns the IK's joint velocities into the next joint state.

A :class:`Plant` is a pure ``init``/``step`` pair with one interface, so that the kinematic plant used
on CPU can be swapped for an MJX physics plant (:func:`bcijax.sim.mjx_plant.mjx_plant`) or, outside the
graph, MuJoCo C (:mod:`bcijax.sim.host_physics`) and the hardware drivers, without touching the trial
code::

    state = plant.init(q0_rad)
    state = plant.grip(state, closed)       # the gripper command (a no-op without a gripper)
    state = plant.step(state, qdot_rad_s, dt_s)
    q_rad = plant.position(state)
    p_m, quat = plant.object_pose(state)    # the physical object (None: the plant has none)
    events = plant.events(state)            # contacts and slips so far (PlantEvents)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


class PlantEvents(NamedTuple):
    """What a physics plant counted so far (zeros for the kinematic plant)."""

    contact_periods: jax.Array  # () int32, control periods with a contact between an arm geom and an obstacle
    touch_periods: jax.Array  # () int32, control periods with the tool on its target surface (WAM pointer)
    slipped: jax.Array  # () bool, a held object slipped out of the gripper


def _kinematic_step(q: jax.Array, qdot: jax.Array, dt_s: jax.Array) -> jax.Array:
    return q + qdot * dt_s


def _identity(q: jax.Array) -> jax.Array:
    return q


def _no_grip(state: Any, closed: jax.Array) -> Any:
    return state


def _no_events(state: Any) -> PlantEvents:
    zero = jnp.zeros((), jnp.int32)
    return PlantEvents(zero, zero, jnp.zeros((), bool))


class Plant(NamedTuple):
    """The plant's pure functions (hashable: use it as a static argument)."""

    init: Callable[[jax.Array], Any]
    step: Callable[[Any, jax.Array, jax.Array], Any]
    position: Callable[[Any], jax.Array]
    grip: Callable[[Any, jax.Array], Any] = _no_grip
    object_pose: Callable[[Any], tuple[jax.Array, jax.Array]] | None = None
    events: Callable[[Any], PlantEvents] = _no_events


#: Ideal joint-velocity tracking, ``q <- q + qdot dt`` (explicit Euler): how the Jaco2's velocity mode
#: behaves at the control rate. Its state is the joint vector itself.
KINEMATIC = Plant(init=_identity, step=_kinematic_step, position=_identity)
