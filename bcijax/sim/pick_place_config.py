"""The configuration of a pick-and-place trial (:mod:`bcijax.sim.pick_place_trial`): its static structure
(:class:`TrialConfig`: what changes shapes or code paths), its traced parameters (:class:`TrialParams`:
sweep any leaf) and the rules they must satisfy together (:data:`PERIOD_SPEC`, :func:`check_trial_params`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.filters import ArgmaxParams, CascadeParams, argmax_filter, cascade_filter
from bcijax.ik import srmtp
from bcijax.params import Integer, ParamSpec, Real, Rule
from bcijax.policies import mode_machine
from bcijax.sim.plant import KINEMATIC, Plant
from bcijax.users import mi
from bcijax.users import pick_place_intention as intention

N_CLASSES = 4
FILTERS = {"cascade": cascade_filter, "argmax": argmax_filter}


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class TrialConfig:
    """Static structure of a trial (what changes shapes or code paths)."""

    ik: srmtp.IKModel  # the arm, its tool, its set-based tasks and the IK law/solver
    filter: str = "cascade"  # "cascade" (the seed's filters) or "argmax" (without filters)
    control_per_filter: int = 4  # control steps per filter step: 4 x 16 Hz = 64 Hz
    n_filter_steps: int = 1920  # trial length in filter steps: 120 s at 16 Hz
    plant: Plant = KINEMATIC
    safety_tol: float = 2e-3  # m or rad: a set-based task below -safety_tol is a safety failure
    place_tol_m: float = 0.06  # m, physics: a placed object within this of the target (the ROA radius)
    upright_tol_rad: float = 0.35  # rad, physics: a placed object tilted by more has fallen over
    log: bool = False  # also return the per-step log (16 Hz)

    def __post_init__(self):
        if self.filter not in FILTERS:
            raise InvalidParameter("filter", self.filter, f"must be one of {sorted(FILTERS)}")
        for name in ("control_per_filter", "n_filter_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise InvalidParameter(name, value, "must be a positive integer")


class TrialParams(NamedTuple):
    """Everything a trial depends on besides its PRNG key (all traced: sweep any leaf)."""

    mi: mi.MIUserParams  # the classifier output model; mi.dt_s is the filter period
    user: intention.PickPlaceUserParams
    filter: CascadeParams | ArgmaxParams
    policy: mode_machine.PolicyParams
    ik: srmtp.IKParams  # ik.dt_s is the control period, mi.dt_s / control_per_filter (PERIOD_SPEC)
    tasks: mode_machine.TaskSequence
    q0_rad: jax.Array  # (nv,) rad, start configuration
    object_m: jax.Array  # (3,) m, where the object's grasp point is at the start (base frame)
    reset_filter_on_switch: jax.Array  # () bool, restart the filter when the mode changes


class _Periods(NamedTuple):
    """The periods a trial's components must agree on (a view of TrialConfig and TrialParams)."""

    mi_dt_s: jax.Array  # () s, the classifier (filter) period
    ik_dt_s: jax.Array  # () s, the IK's integration period
    control_per_filter: jax.Array  # () int, control steps per filter step (TrialConfig)


#: The cross-field rule on the trial's periods.
PERIOD_SPEC = ParamSpec(
    _Periods,
    {
        "mi_dt_s": Real(0.0, lo_open=True),
        "ik_dt_s": Real(0.0, lo_open=True),
        "control_per_filter": Integer(1),
    },
    rules=[
        Rule(
            ("mi_dt_s", "ik_dt_s", "control_per_filter"),
            lambda f, c, n: np.abs(f - n * c) <= 1e-6 * f,
            "ik.dt_s must equal the control period mi.dt_s / control_per_filter (relative tolerance 1e-6)",
        )
    ],
)


def check_trial_params(config: TrialConfig, params: TrialParams) -> None:
    """Raise :class:`~bcijax.errors.InvalidParameter` if ``params`` do not fit ``config``.

    Rules: :data:`PERIOD_SPEC` (``ik.dt_s = mi.dt_s / control_per_filter``, elementwise over batch
    axes); ``q0_rad`` has one angle per joint of ``config.ik``; ``object_m`` is a 3-vector.
    Needs concrete values (call it outside ``jit``).
    """
    PERIOD_SPEC.build(
        {
            "mi_dt_s": np.asarray(params.mi.dt_s, np.float64),
            "ik_dt_s": np.asarray(params.ik.dt_s, np.float64),
            "control_per_filter": config.control_per_filter,
        }
    )
    nv = len(config.ik.vmax)
    if np.shape(params.q0_rad)[-1:] != (nv,):
        raise InvalidParameter("q0_rad", np.shape(params.q0_rad), f"must end with one angle per joint ({nv})")
    if np.shape(params.object_m)[-1:] != (3,):
        raise InvalidParameter("object_m", np.shape(params.object_m), "must be a 3-vector (m, base frame)")


def trial_params(
    config: TrialConfig,
    *,
    mi: mi.MIUserParams,
    user: intention.PickPlaceUserParams,
    filter: CascadeParams | ArgmaxParams,
    policy: mode_machine.PolicyParams,
    ik: srmtp.IKParams,
    tasks: mode_machine.TaskSequence,
    q0_rad,
    object_m=None,
    reset_filter_on_switch: bool = True,
) -> TrialParams:
    """Validated :class:`TrialParams` for ``config`` (:func:`check_trial_params`).

    ``object_m`` defaults to the first task's target (the object is where the first grasp expects it).
    """
    dtype = policy.v_des_m_s.dtype
    params = TrialParams(
        mi=mi,
        user=user,
        filter=filter,
        policy=policy,
        ik=ik,
        tasks=tasks,
        q0_rad=jnp.asarray(q0_rad, dtype),
        object_m=jnp.asarray(tasks.target_m[0] if object_m is None else object_m, dtype),
        reset_filter_on_switch=jnp.asarray(reset_filter_on_switch, bool),
    )
    check_trial_params(config, params)
    return params
