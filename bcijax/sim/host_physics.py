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

Both give views of some of their rows behind the same interface (``part(rows)``, a slice): the
pipelined runner (:mod:`bcijax.sim.pipelined`) steps each lane's rows on its own (MuJoCo C steps only
those simulations: ``Batch.step(ids)``), with the same operations per simulation as the whole batch.
"""

from __future__ import annotations

import mujoco
import mujoco.batch
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.sim import physics
from bcijax.sim.plant import PlantEvents

ALL = slice(None)  # every row of a batch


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
        return self._object_pose(ALL)

    def grip(self, closed: np.ndarray) -> None:
        """The gripper command ``closed`` ((n,) bool) for the next period."""
        self._grip(closed, ALL)

    def step(self, qdot_rad_s: np.ndarray, dt_s: float) -> None:
        """One control period with the joint-velocity command ``qdot_rad_s`` (n, 7) rad/s."""
        self._step(qdot_rad_s, dt_s, ALL)

    def part(self, rows: slice) -> BatchPhysicsRows:
        """A view of the simulations ``rows`` (a slice) behind the runner's interface, for the pipelined
        runner (:mod:`bcijax.sim.pipelined`): its ``grip`` and ``step`` update those rows only (MuJoCo C
        steps only their simulations), the same operations per simulation as on the whole batch."""
        return BatchPhysicsRows(self, rows)

    def _grip(self, closed: np.ndarray, rows: slice) -> None:
        lay = self.layout
        if lay.weld < 0:
            return
        xpos, xquat = self.batch.bind("xpos")[rows], self.batch.bind("xquat")[rows]
        sensors = self.batch.bind("sensordata")[rows]
        a = lay.object_contact_force
        constraint = self.batch.bind("qfrc_constraint")[rows, lay.object_dof : lay.object_dof + 3]
        force = physics.weld_force(np, constraint, sensors[:, a : a + 3])
        p_obj, q_obj = self._object_pose(rows)
        state = physics.GripState(*(x[rows] for x in self.grip_state))
        new = physics.grip_update(
            np,
            self.config,
            state,
            np.asarray(closed, bool),
            xpos[:, lay.hand_body],
            xquat[:, lay.hand_body],
            p_obj,
            q_obj,
            force,
        )
        self.grip_state = _with_rows(self.grip_state, rows, new)

    def _step(self, qdot_rad_s: np.ndarray, dt_s: float, rows: slice) -> None:
        m = len(range(*rows.indices(self.n)))
        qdot = np.asarray(qdot_rad_s, float)
        if qdot.shape != (m, self.layout.nv_arm) or not np.all(np.isfinite(qdot)):
            raise InvalidParameter("qdot_rad_s", qdot.shape, f"must be ({m}, 7) finite velocities (rad/s)")
        drive = physics.DriveState(*(x[rows] for x in self.drive))
        drive, ctrl = physics.drive_command(np, self.config, drive, qdot, dt_s)
        self.drive = _with_rows(self.drive, rows, drive)
        self._ctrl[rows] = ctrl
        if self._eq_active is not None:
            w, grip = self.layout.weld, self.grip_state
            self._eq_active[rows, w] = grip.welded[rows]
            self._eq_data[rows, w, 3:10] = grip.relpose[rows]
            qvel = self._qvel[rows]  # a view: the in-place update below writes the batch's rows
            qvel[grip.released[rows], self.layout.object_dof + 2] -= physics.WAKE_SPEED_M_S
        ids = None if m == self.n else np.arange(self.n, dtype=np.int32)[rows]
        self.batch.step(ids, nstep=self.config.substeps)
        found = self.batch.bind("sensordata")[rows][:, self.layout.contact_sensors] > 0
        self.contact_periods[rows] += np.any(found & ~self.layout.touch, axis=1)
        self.touch_periods[rows] += np.any(found & self.layout.touch, axis=1)

    def _object_pose(self, rows: slice):
        a = self.layout.object_qpos
        if a < 0:
            return None
        return self._qpos[rows, a : a + 3].copy(), self._qpos[rows, a + 3 : a + 7].copy()

    def events(self) -> PlantEvents:
        return PlantEvents(
            self.contact_periods.copy(), self.touch_periods.copy(), self.grip_state.slipped.copy()
        )


def _with_rows(state, rows: slice, new):
    """``state`` (a NamedTuple of (n, ...) arrays) with ``new`` in its ``rows``: ``new`` itself for every
    row, else fresh arrays (the state's arrays are never written in place: a caller may hold them)."""
    if rows == ALL:
        return new
    out = []
    for old, value in zip(state, new, strict=True):
        old = np.array(old)
        old[rows] = value
        out.append(old)
    return type(state)(*out)


class BatchPhysicsRows:
    """The simulations ``rows`` of a :class:`BatchPhysics` behind the runner's interface (``position``,
    ``object_pose``, ``grip``, ``step``); the batch itself resets and counts the events."""

    def __init__(self, physics_: BatchPhysics, rows: slice):
        self.whole, self.rows, self.config = physics_, rows, physics_.config
        self.n = len(range(*rows.indices(physics_.n)))

    def position(self) -> np.ndarray:
        return self.whole._qpos[self.rows, : self.whole.layout.nv_arm].copy()

    def object_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self.whole._object_pose(self.rows)

    def grip(self, closed: np.ndarray) -> None:
        self.whole._grip(closed, self.rows)

    def step(self, qdot_rad_s: np.ndarray, dt_s: float) -> None:
        self.whole._step(qdot_rad_s, dt_s, self.rows)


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

    def part(self, rows: slice) -> KinematicRows:
        """A view of the rows ``rows`` (a slice), as :meth:`BatchPhysics.part`."""
        return KinematicRows(self, rows)

    def events(self) -> PlantEvents:
        zero = np.zeros(self.n, np.int32)
        return PlantEvents(zero, zero, np.zeros(self.n, bool))


class KinematicRows:
    """The rows ``rows`` of a :class:`KinematicPhysics` behind the runner's interface."""

    def __init__(self, plant: KinematicPhysics, rows: slice):
        self.whole, self.rows = plant, rows
        self.n = len(range(*rows.indices(plant.n)))

    def position(self) -> np.ndarray:
        return self.whole.q[self.rows].copy()

    def object_pose(self):
        return np.full((self.n, 3), np.nan), np.full((self.n, 4), np.nan)

    def grip(self, closed: np.ndarray) -> None:
        pass

    def step(self, qdot_rad_s: np.ndarray, dt_s) -> None:
        q = self.whole.q
        q[self.rows] = q[self.rows] + np.asarray(qdot_rad_s) * dt_s
