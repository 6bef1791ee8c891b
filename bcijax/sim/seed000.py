"""Seed 000's pick-and-place experiment as default parameters: the scene, the start, every component.

:func:`experiment` returns a :class:`~bcijax.sim.pick_place.TrialConfig` and
:class:`~bcijax.sim.pick_place.TrialParams` for the Jaco2 table scene (``jaco2_table``): the bottle
and the two ROAs of the scene, the start pose above the table in the user 2-D orientation, the default
synthetic users, the seed's filter cascade (or the raw argmax), and the set-based IK (fast path,
recursive law) with the Jaco2's joint limits and a table clearance for the tool and the wrist.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bcijax.errors import BcijaxError
from bcijax.filters import argmax_params, cascade_params
from bcijax.ik import quaternion, srmtp
from bcijax.policies import pick_place
from bcijax.robots import load_model
from bcijax.sim.pick_place import TrialConfig, TrialParams
from bcijax.users import mi_user_params, pick_place_user

#: Kinova's "home" configuration of the j2s7s300 (deg), from which the start configuration is solved.
KINOVA_HOME_DEG = (275.0, 175.0, 0.0, 43.0, 265.0, 257.0, 280.0)
#: Start position of the grasp site (m, base frame); the orientation is the user 2-D one.
START_M = (-0.55, 0.10, 0.30)
CONTROL_HZ = 64.0
GUARDED_BODIES = ("link6",)


def scene_points() -> dict[str, np.ndarray]:
    """Bottle grasp point and the two ROA centres (at the grasp point's height) from the scene file."""
    model = load_model("jaco2_table")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)

    def site(name):
        return data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)].copy()

    bottle = site("bottle_grasp")
    return {
        "bottle_m": bottle,
        "roa1_m": np.array([*site("roa1")[:2], bottle[2]]),
        "roa2_m": np.array([*site("roa2")[:2], bottle[2]]),
    }


@functools.lru_cache(maxsize=4)
def ik_model(law: str = "recursive") -> srmtp.IKModel:
    return srmtp.ik_model(load_model("jaco2_table"), "grasp", GUARDED_BODIES, law=law, solver="cholesky")


@functools.lru_cache(maxsize=4)
def start_configuration(start_m: tuple[float, float, float] = START_M, candidates: int = 256) -> np.ndarray:
    """Joint angles with the grasp site at ``start_m`` in the user 2-D orientation.

    Solved by the IK itself: ``candidates`` closed-loop runs (10 s each) from fixed pseudo-random
    configurations; of those that converge (1e-4 m, 1e-3) inside every set-based task, the one closest
    to Kinova's home :data:`KINOVA_HOME_DEG`. Raises if none converges.
    """
    model = ik_model()
    params = srmtp.ik_params(table_z_m=0.0, table_clearance_m=0.04, dt_s=1 / CONTROL_HZ)
    R = quaternion.to_matrix(jnp.asarray(pick_place.seed_quaternion("user_2d"), jnp.float32))
    p_t = jnp.asarray(start_m, jnp.float32)
    lower = np.array(
        [0.0 if i not in model.limited else model.lower[model.limited.index(i)] for i in range(7)]
    )
    upper = np.array(
        [2 * np.pi if i not in model.limited else model.upper[model.limited.index(i)] for i in range(7)]
    )
    rng = np.random.default_rng(0)
    q0 = jnp.asarray(rng.uniform(lower + 0.2, upper - 0.2, (candidates, 7)), jnp.float32)

    def solve(q):
        q_end, log = srmtp.rollout(model, params, q, p_t, R, 10 * 64)
        return q_end, log.pos_error_m[-1], log.ori_error[-1], jnp.min(log.sigma)

    q_end, pos, ori, sigma = (np.asarray(a) for a in jax.jit(jax.vmap(solve))(q0))
    ok = (pos < 1e-4) & (ori < 1e-3) & (sigma > 0)
    if not ok.any():
        raise BcijaxError(f"no IK run reached the start pose {start_m} (best error {pos.min():.2e} m)")
    home = np.deg2rad(KINOVA_HOME_DEG)
    wrapped = np.angle(np.exp(1j * (q_end - home)))  # continuous joints: distance modulo 2 pi
    best = np.flatnonzero(ok)[np.argmin(np.linalg.norm(wrapped[ok], axis=1))]
    return q_end[best]


def experiment(
    filter: str = "cascade",
    accuracy: float = 0.68,
    max_time_s: float = 120.0,
    law: str = "recursive",
    log: bool = False,
    dtype=jnp.float32,
) -> tuple[TrialConfig, TrialParams]:
    """The seed's experiment with every default (``filter``: "cascade" or "argmax")."""
    model = ik_model(law)
    config = TrialConfig(
        ik=model,
        filter=filter,
        control_per_filter=round(CONTROL_HZ / 16),
        n_filter_steps=round(max_time_s * 16),
        log=log,
    )
    points = scene_points()
    filter_params = cascade_params(dtype=dtype) if filter == "cascade" else argmax_params(dtype=dtype)
    params = TrialParams(
        mi=mi_user_params(4, accuracy=accuracy, dtype=dtype),
        user=pick_place_user.pick_place_user_params(dtype=dtype),
        filter=filter_params,
        policy=pick_place.policy_params(travel_z_m=START_M[2], dtype=dtype),
        ik=srmtp.ik_params(table_z_m=0.0, table_clearance_m=0.04, dt_s=1 / CONTROL_HZ, dtype=dtype),
        tasks=pick_place.pick_and_place_tasks(**points, dtype=dtype),
        q0_rad=jnp.asarray(start_configuration(), dtype),
        reset_filter_on_switch=jnp.asarray(True),
    )
    return config, params
