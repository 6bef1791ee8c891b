"""The physics plant outside the graph: MuJoCo C steps a batch of scenes of :mod:`bcijax.sim.physics`,
multi-threaded across cores (``mujoco.batch.Batch``, one persistent ``MjData`` per simulation).

:class:`BatchPhysics` is what the host-stepped runner (:mod:`bcijax.sim.host_stepped`) drives between
two calls of the jitted control step, the same sequence per control period as the MJX plant
(:mod:`bcijax.sim.mjx_plant`):

1. :meth:`grip`: :func:`physics.grip_update` on the object's pose and the constraint force on it, as
   the last substep computed them;
2. :meth:`step`: the controls from the joint-velocity command (:func:`physics.drive_command`), the
   weld, then ``substeps`` calls of ``mj_step`` per simulation; a period with a contact between an arm
   geom and an obstacle (the contact sensors of the last substep) counts once.

:class:`KinematicPhysics` is the same interface for the kinematic plant ``q <- q + qdot dt`` (NumPy):
the host-stepped runner on it must reproduce the in-graph kinematic trial, which tests the runner.
"""

from __future__ import annotations

import mujoco
import mujoco.batch
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.sim import physics
from bcijax.sim.plant import PlantEvents


class BatchPhysics:
    """``n`` simulations of the scene of ``config`` on ``nthread`` threads (0: every core)."""

    def __init__(self, config: physics.PhysicsConfig, n: int, nthread: int = 0):
        if not (isinstance(n, int) and n >= 1):
            raise InvalidParameter("n", n, "must be a positive integer (simulations)")
        self.config = config
        self.model, self.layout = physics.scene(config)
        self.n = n
        self.batch = mujoco.batch.Batch(self.model, n, nthread=nthread, persistent=True)
        self._qpos = self.batch.bind("qpos")
        self._qvel = self.batch.bind("qvel")
        self._ctrl = self.batch.bind("ctrl")
        self._act = self.batch.bind("act")
        self._eq_active = self.batch.bind("eq_active") if self.model.neq else None
        self._eq_data = self.batch.expand("eq_data") if self.model.neq else None

    def reset(self, q0_rad: np.ndarray) -> None:
        """Every simulation at rest with the arm at ``q0_rad`` ((n, 7) or (7,) rad), the object where
        the scene puts it, the gripper open, the counters zero."""
        q0 = np.broadcast_to(np.asarray(q0_rad, float), (self.n, self.layout.nv_arm))
        if not np.all(np.isfinite(q0)):
            raise InvalidParameter("q0_rad", q0.tolist(), "must be finite joint angles (rad)")
        self.batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._qpos[:] = self.model.qpos0
        self._qpos[:, : self.layout.nv_arm] = q0
        self._qvel[:] = 0.0
        self._act[:] = 0.0
        self.drive = physics.drive_init(q0.copy())
        self._ctrl[:] = q0 if self.model.nu else 0.0
        self.grip_state = physics.grip_init(np, (self.n,))
        if self._eq_active is not None:
            self._eq_active[:] = 0.0
        self.batch.forward()
        self.contact_periods = np.zeros(self.n, np.int32)
        self.touch_periods = np.zeros(self.n, np.int32)

    def position(self) -> np.ndarray:
        """(n, 7) rad, the arm's joint angles (a copy)."""
        return self._qpos[:, : self.layout.nv_arm].copy()

    def object_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """((n, 3) m, (n, 4)) the object's position and orientation, or None without an object."""
        a = self.layout.object_qpos
        if a < 0:
            return None
        return self._qpos[:, a : a + 3].copy(), self._qpos[:, a + 3 : a + 7].copy()

    def grip(self, closed: np.ndarray) -> None:
        """The gripper command ``closed`` ((n,) bool) for the next period."""
        lay = self.layout
        if lay.weld < 0:
            return
        xpos, xquat = self.batch.bind("xpos"), self.batch.bind("xquat")
        sensors = self.batch.bind("sensordata")
        a = lay.object_contact_force
        constraint = self.batch.bind("qfrc_constraint")[:, lay.object_dof : lay.object_dof + 3]
        force = physics.weld_force(np, constraint, sensors[:, a : a + 3])
        p_obj, q_obj = self.object_pose()
        self.grip_state = physics.grip_update(
            np,
            self.config,
            self.grip_state,
            np.asarray(closed, bool),
            xpos[:, lay.hand_body],
            xquat[:, lay.hand_body],
            p_obj,
            q_obj,
            force,
        )

    def step(self, qdot_rad_s: np.ndarray, dt_s: float) -> None:
        """One control period with the joint-velocity command ``qdot_rad_s`` (n, 7) rad/s."""
        qdot = np.asarray(qdot_rad_s, float)
        if qdot.shape != (self.n, self.layout.nv_arm) or not np.all(np.isfinite(qdot)):
            raise InvalidParameter(
                "qdot_rad_s", qdot.shape, f"must be ({self.n}, 7) finite velocities (rad/s)"
            )
        self.drive, ctrl = physics.drive_command(np, self.config, self.drive, qdot, dt_s)
        self._ctrl[:] = ctrl
        if self._eq_active is not None:
            w = self.layout.weld
            self._eq_active[:, w] = self.grip_state.welded
            self._eq_data[:, w, 3:10] = self.grip_state.relpose
            released = self.grip_state.released
            self._qvel[released, self.layout.object_dof + 2] -= physics.WAKE_SPEED_M_S
        self.batch.step(nstep=self.config.substeps)
        found = self.batch.bind("sensordata")[:, self.layout.contact_sensors] > 0
        self.contact_periods += np.any(found & ~self.layout.touch, axis=1)
        self.touch_periods += np.any(found & self.layout.touch, axis=1)

    def events(self) -> PlantEvents:
        return PlantEvents(
            self.contact_periods.copy(), self.touch_periods.copy(), self.grip_state.slipped.copy()
        )


class KinematicPhysics:
    """The kinematic plant ``q <- q + qdot dt`` behind :class:`BatchPhysics`'s interface (NumPy)."""

    def __init__(self, n: int, nv: int = 7):
        self.n, self.nv = n, nv

    def reset(self, q0_rad: np.ndarray) -> None:
        self.q = np.array(np.broadcast_to(np.asarray(q0_rad), (self.n, self.nv)))

    def position(self) -> np.ndarray:
        return self.q.copy()

    def object_pose(self):
        """NaN: no physical object (so that the host step compiles as for a physics plant)."""
        return np.full((self.n, 3), np.nan), np.full((self.n, 4), np.nan)

    def grip(self, closed: np.ndarray) -> None:
        pass

    def step(self, qdot_rad_s: np.ndarray, dt_s) -> None:
        self.q = self.q + np.asarray(qdot_rad_s) * dt_s

    def events(self) -> PlantEvents:
        zero = np.zeros(self.n, np.int32)
        return PlantEvents(zero, zero, np.zeros(self.n, bool))
