"""The physics plant in the graph: MJX steps a scene of :mod:`bcijax.sim.physics` inside the trial's
``lax.scan`` (for GPUs; on a CPU, for small batches: see docs/physics.md for its speed).

One control period of :func:`mjx_plant`'s ``step(state, qdot, dt)``, the same sequence as the
host-stepped runner's (:mod:`bcijax.sim.host_physics`), so that both agree:

1. the gripper (``grip(state, closed)``, called by the trial before ``step``): :func:`physics.grip_update`
   on the object's pose and the constraint force on it, as the last substep computed them;
2. the controls from the joint-velocity command (:func:`physics.drive_command`), the weld's state;
3. ``substeps`` MJX steps (``mjx.step``);
4. the contact sensors of the last substep: a period with a contact between an arm geom and an obstacle
   counts once (``contact_periods``); the pointer on the board counts as ``touch_periods``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from bcijax.sim import physics
from bcijax.sim.plant import Plant, PlantEvents


class MjxState(NamedTuple):
    """The in-graph physics plant's state (one simulation)."""

    data: mjx.Data  # the MJX simulation
    drive: physics.DriveState  # the joint reference the servos track
    grip: physics.GripState  # the grasp weld
    contact_periods: jax.Array  # () int32, control periods with an arm-obstacle contact
    touch_periods: jax.Array  # () int32, control periods with the pointer on the board


@functools.lru_cache(maxsize=8)
def _device_model(config: physics.PhysicsConfig) -> mjx.Model:
    model, _ = physics.scene(config, for_mjx=True)
    return mjx.put_model(model)


def _weld_force(data: mjx.Data) -> jax.Array:
    """|weld force| on the object (N): the weld's translational constraint rows (the scene's only
    equality, whose rows come first; anchored at the object's origin, so the rows' force is the force
    on the object, world frame). MuJoCo C computes the same from the constraint and contact forces
    (:func:`bcijax.sim.physics.weld_force`)."""
    return jnp.linalg.norm(data._impl.efc_force[:3])


@functools.lru_cache(maxsize=8)
def mjx_plant(config: physics.PhysicsConfig) -> Plant:
    """The MJX :class:`~bcijax.sim.plant.Plant` of ``config`` (cached; hashable, a static argument).

    ``step``'s ``dt`` must be ``config.control_dt_s`` (the scene's timestep is fixed at build time).
    """
    model, layout = physics.scene(config, for_mjx=True)
    mx = _device_model(config)
    qpos0 = np.asarray(model.qpos0)
    weld = layout.weld

    def init(q0_rad):
        dtype = mx.opt.timestep.dtype
        data = mjx.make_data(mx)
        qpos = jnp.asarray(qpos0, dtype).at[: layout.nv_arm].set(jnp.asarray(q0_rad, dtype))
        ctrl = jnp.zeros(mx.nu, dtype).at[: layout.nv_arm].set(jnp.asarray(q0_rad, dtype))  # as BatchPhysics
        data = mjx.forward(mx, data.replace(qpos=qpos, ctrl=ctrl))
        grip = physics.grip_init(jnp)
        grip = grip._replace(relpose=grip.relpose.astype(dtype))
        zero = jnp.zeros((), jnp.int32)
        return MjxState(data, physics.drive_init(jnp.asarray(q0_rad, dtype)), grip, zero, zero)

    def grip(state: MjxState, closed):
        data = state.data
        if weld < 0:
            return state
        p_obj, q_obj = (
            data.qpos[layout.object_qpos : layout.object_qpos + 3],
            data.qpos[layout.object_qpos + 3 : layout.object_qpos + 7],
        )
        new = physics.grip_update(
            jnp,
            config,
            state.grip,
            jnp.asarray(closed, bool),
            data.xpos[layout.hand_body],
            data.xquat[layout.hand_body],
            p_obj,
            q_obj,
            _weld_force(data),
        )
        return state._replace(grip=new)

    def step(state: MjxState, qdot_rad_s, dt_s):
        data = state.data
        drive, ctrl = physics.drive_command(
            jnp, config, state.drive, jnp.asarray(qdot_rad_s, data.qpos.dtype), dt_s
        )
        m = mx
        if weld >= 0:
            eq_data = mx.eq_data.at[weld, 3:10].set(state.grip.relpose)
            m = mx.replace(eq_data=eq_data)
            eq_active = data.eq_active.at[weld].set(state.grip.welded)
            wake = jnp.where(state.grip.released, physics.WAKE_SPEED_M_S, 0.0)  # as BatchPhysics
            qvel = data.qvel.at[layout.object_dof + 2].add(-wake)
            data = data.replace(eq_active=eq_active, qvel=qvel)
        data = data.replace(ctrl=ctrl)
        data = jax.lax.fori_loop(0, config.substeps, lambda _, d: mjx.step(m, d), data)
        found = data.sensordata[layout.contact_sensors] > 0
        touch = jnp.asarray(layout.touch)
        contact = jnp.any(found & ~touch).astype(jnp.int32)
        touched = jnp.any(found & touch).astype(jnp.int32)
        return MjxState(
            data, drive, state.grip, state.contact_periods + contact, state.touch_periods + touched
        )

    def position(state: MjxState):
        return state.data.qpos[: layout.nv_arm]

    def object_pose(state: MjxState):
        a = layout.object_qpos
        return state.data.qpos[a : a + 3], state.data.qpos[a + 3 : a + 7]

    def events(state: MjxState) -> PlantEvents:
        return PlantEvents(state.contact_periods, state.touch_periods, state.grip.slipped)

    return Plant(
        init=init,
        step=step,
        position=position,
        grip=grip,
        object_pose=object_pose if layout.object_body >= 0 else None,
        events=events,
    )
