"""A simulated Kinova Gen2 SDK driving MuJoCo C physics of the ``jaco2`` model.

Two backends expose the same function table (the SDK subset of :data:`hardware.jaco2.sdk.SDK_FUNCTIONS`
plus the ``Sim*`` functions of :data:`SIM_FUNCTIONS`), and both are reached through ctypes function
pointers bound by the same :class:`~hardware.jaco2.sdk.KinovaSdk` as the vendor library:

- ``"c"``: ``sim_sdk.c`` compiled with the system C compiler (``cc -shared -fPIC -O2``) into a cache
  directory keyed by the source hash (``$BCIJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/bcijax`` or
  ``~/.cache/bcijax``, else the temp directory), never into the package;
- ``"python"``: a pure-Python stand-in with the same semantics, each function wrapped in a ``CFUNCTYPE``
  thunk (for machines without a compiler). ``"auto"`` picks ``"c"`` when ``cc`` exists.

Time is simulated and advanced deterministically: each ``GetAngularPosition`` first runs one control
period (10 ms) of physics under the command in force (``auto_step``), and :meth:`SimJaco2.advance` runs
any number of periods without a reading. The command in force is the last angular-velocity point,
clamped to the model's joint speed limits, or zero once no point has arrived for ``watchdog_s`` (0.5 s).
The fingers (three, SDK units: 0 open to :data:`FINGER_MAX` closed, start open) live only in the
simulator's state, because the MuJoCo ``jaco2`` model has no finger joints: each period they move by the
finger velocities (units/s) of the command in force (``HandMode`` VELOCITY_MODE or POSITION_MODE in an
angular-velocity point; HAND_NOMOVEMENT: still), clamped to the range; ``GetAngularPosition`` reports
them in ``Fingers``. Physics: the model's velocity actuators (``ctrl`` = joint velocity, model
convention, rad/s; kv 20 and 5) with gravity compensated on every body (``body_gravcomp = 1``), as
the arm's base compensates gravity.
The C library keeps one state per process: the newest :class:`SimJaco2` owns it.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from bcijax.errors import InvalidParameter
from bcijax.hardware.driver import DriverError
from bcijax.hardware.jaco2.sdk import NO_ERROR_KINOVA, SDK_FUNCTIONS, KinovaSdk, angular_info_to_array
from bcijax.robots import arm_limits, model_path, park_pose
from bcijax.robots.jaco2_api import JACO2_JOINT1_SIGN, model_rad_to_api_deg

_SOURCE = Path(__file__).with_name("sim_sdk.c")
N = 7
_F7 = ctypes.c_float * N
_PF = ctypes.POINTER(ctypes.c_float)
_F3 = ctypes.c_float * 3

#: finger position of a fully closed hand in the simulator, SDK units (kinova-ros ``kinova_comm.cpp``:
#: "from 0 to about 6800"); the fingers are clamped to [0, FINGER_MAX].
FINGER_MAX = 6800.0

#: physics hook: (dt_s, command deg/s [7], angles deg [7] in/out, velocities deg/s [7] out) -> 0 if ok
STEP_HOOK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double, _PF, _PF, _PF)

#: name -> (restype, argtypes) of the simulator-side functions of both backends.
SIM_FUNCTIONS: dict[str, tuple] = {
    "SimReset": (None, (_PF, _PF, ctypes.c_double, ctypes.c_double, ctypes.c_int)),
    "SimSetHook": (None, (STEP_HOOK,)),
    "SimStep": (ctypes.c_int, (ctypes.c_double,)),
    "SimSetAngles": (None, (_PF,)),
    "SimTime": (ctypes.c_double, ()),
    "SimPointCount": (ctypes.c_long, ()),
    "SimEraseCount": (ctypes.c_long, ()),
    "SimFlags": (ctypes.c_int, ()),
    "SimLastPoint": (None, (_PF,)),
    "SimSetError": (ctypes.c_int, (ctypes.c_char_p, ctypes.c_int)),
    "SimFingers": (None, (_PF,)),
    "SimFingerPoint": (None, (_PF,)),
    "SimSetFingers": (None, (_PF,)),
}
_LAYOUT_FUNCTIONS = {
    "SimLayoutCount": (ctypes.c_int, ()),
    "SimLayoutName": (ctypes.c_char_p, (ctypes.c_int,)),
    "SimLayoutValue": (ctypes.c_long, (ctypes.c_int,)),
}


def cache_dir() -> Path:
    """Where the compiled simulator goes (see the module docstring); created if needed."""
    root = os.environ.get("BCIJAX_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME")
    base = Path(root) / "bcijax" if root else Path.home() / ".cache" / "bcijax"
    for path in (base / "jaco2_sim", Path(tempfile.gettempdir()) / f"bcijax-jaco2-sim-{os.getuid()}"):
        try:
            path.mkdir(parents=True, exist_ok=True)
            if os.access(path, os.W_OK):
                return path
        except OSError:
            continue
    raise DriverError("no writable cache directory for the simulated Jaco2 SDK")


def c_compiler() -> str | None:
    """The system C compiler (``$CC`` or ``cc``), or None."""
    return shutil.which(os.environ.get("CC", "cc"))


def build_sim_library() -> Path:
    """Compile ``sim_sdk.c`` once per source hash; return the shared library's path."""
    cc = c_compiler()
    if cc is None:
        raise DriverError("no C compiler (cc) to build the simulated Jaco2 SDK; use backend='python'")
    digest = hashlib.sha256(_SOURCE.read_bytes()).hexdigest()[:16]
    out = cache_dir() / f"libjaco2_sim_{digest}.so"
    if not out.exists():
        tmp = out.with_name(f"{out.name}.{os.getpid()}.tmp")
        cmd = [cc, "-shared", "-fPIC", "-O2", "-o", str(tmp), str(_SOURCE), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
        if done.returncode != 0:
            raise DriverError(f"building the simulated Jaco2 SDK failed: {' '.join(cmd)}\n{done.stderr}")
        os.replace(tmp, out)  # atomic: parallel test workers never load a half-written file
    return out


class _PySimState:
    """The pure-Python stand-in: the semantics of ``sim_sdk.c``, function for function (float32 state)."""

    def __init__(self):
        self.errors: dict[str, int] = {}
        self.api = self.control = self.angular = False
        self.auto_step, self.hook = True, None
        self.angles = np.zeros(N, np.float32)
        self.velocities = np.zeros(N, np.float32)
        self.point = np.zeros(N, np.float32)
        self.fingers = np.zeros(3, np.float32)  # SDK units, open
        self.finger_point = np.zeros(3, np.float32)  # units/s
        self.limits = np.array([36, 36, 36, 36, 48, 48, 48], np.float32)
        self.now, self.point_t, self.watchdog, self.period = 0.0, -1e300, 0.5, 0.01
        self.n_points = self.n_erase = 0

    def _guard(self, name):
        if self.errors.get(name):
            return self.errors[name]
        return 2101 if name != "InitAPI" and not self.api else NO_ERROR_KINOVA

    def _simple(self, name, attr, value):
        code = self._guard(name)
        if code == NO_ERROR_KINOVA:
            setattr(self, attr, value)
            if name == "CloseAPI":
                self.control = False
        return code

    def InitAPI(self):
        return self._simple("InitAPI", "api", True)

    def CloseAPI(self):
        return self._simple("CloseAPI", "api", False)

    def StartControlAPI(self):
        return self._simple("StartControlAPI", "control", True)

    def StopControlAPI(self):
        return self._simple("StopControlAPI", "control", False)

    def SetAngularControl(self):
        return self._simple("SetAngularControl", "angular", True)

    def EraseAllTrajectories(self):
        code = self._guard("EraseAllTrajectories")
        if code == NO_ERROR_KINOVA:
            self.point[:], self.finger_point[:], self.point_t = 0.0, 0.0, -1e300
            self.n_erase += 1
        return code

    def SendBasicTrajectory(self, p):
        code = self._guard("SendBasicTrajectory")
        if code != NO_ERROR_KINOVA:
            return code
        v = angular_info_to_array(p.Position.Actuators).astype(np.float32)
        if p.Position.Type != 8 or not np.all(np.isfinite(v)):
            return 2100
        f = np.zeros(3, np.float32)
        if p.Position.HandMode in (1, 2):  # POSITION_MODE, VELOCITY_MODE: finger velocities, units/s
            f = np.array([p.Position.Fingers.Finger1, p.Position.Fingers.Finger2,
                          p.Position.Fingers.Finger3], np.float32)  # fmt: skip
            if not np.all(np.isfinite(f)):
                return 2100
        elif p.Position.HandMode != 0:
            return 2100
        if self.control:
            self.finger_point[:] = f
            self.point[:] = np.clip(v, -self.limits, self.limits)
            self.point_t = self.now
            self.n_points += 1
        return code

    SendAdvanceTrajectory = SendBasicTrajectory

    def _fresh(self):
        return self.control and self.angular and (self.now - self.point_t) < self.watchdog - 1e-9

    def _command(self):
        return self.point.copy() if self._fresh() else np.zeros(N, np.float32)

    def SimStep(self, dt):
        fresh = self._fresh()
        if self.hook is not None:
            angles, vel = _F7(*self.angles), _F7()
            if self.hook(dt, _F7(*self._command()), angles, vel) != 0:
                return 666
            self.angles[:], self.velocities[:] = angles, vel
        if fresh:  # float32 arithmetic, as in C
            moved = self.fingers + (self.finger_point.astype(np.float64) * dt).astype(np.float32)
            self.fingers[:] = np.clip(moved, np.float32(0.0), np.float32(FINGER_MAX))
        self.now += dt
        return NO_ERROR_KINOVA

    def _fill(self, out, values, fingers=(0.0, 0.0, 0.0)):
        ctypes.memset(out, 0, ctypes.sizeof(out.contents))
        for i, v in enumerate(values, start=1):
            setattr(out.contents.Actuators, f"Actuator{i}", float(v))
        for i, v in enumerate(fingers, start=1):
            setattr(out.contents.Fingers, f"Finger{i}", float(v))
        return NO_ERROR_KINOVA

    def GetAngularPosition(self, out):
        code = self._guard("GetAngularPosition")
        if code == NO_ERROR_KINOVA and self.auto_step:
            code = self.SimStep(self.period)
        return self._fill(out, self.angles, self.fingers) if code == NO_ERROR_KINOVA else code

    def GetAngularCommand(self, out):
        code = self._guard("GetAngularCommand")
        return self._fill(out, self._command()) if code == NO_ERROR_KINOVA else code

    def GetAngularVelocity(self, out):
        code = self._guard("GetAngularVelocity")
        return self._fill(out, self.velocities) if code == NO_ERROR_KINOVA else code

    def SimReset(self, angles, limits, watchdog, period, autostep):
        self.__init__()
        self.angles[:], self.limits[:] = angles[:N], limits[:N]
        self.watchdog, self.period, self.auto_step = watchdog, period, bool(autostep)

    def SimSetHook(self, hook):
        self.hook = hook

    def SimSetAngles(self, angles):
        self.angles[:] = angles[:N]

    def SimTime(self):
        return self.now

    def SimPointCount(self):
        return self.n_points

    def SimEraseCount(self):
        return self.n_erase

    def SimFlags(self):
        return int(self.api) | int(self.control) << 1 | int(self.angular) << 2

    def SimLastPoint(self, out):
        for i in range(N):
            out[i] = float(self.point[i])

    def SimFingers(self, out):
        for i in range(3):
            out[i] = float(self.fingers[i])

    def SimFingerPoint(self, out):
        for i in range(3):
            out[i] = float(self.finger_point[i])

    def SimSetFingers(self, f):
        self.fingers[:] = f[:3]

    def SimSetError(self, name, code):
        key = name.decode()
        if key not in SDK_FUNCTIONS:
            return 0
        self.errors[key] = 0 if code == NO_ERROR_KINOVA else code
        return 1


class PythonSimLibrary:
    """The stand-in's function table: attribute ``name`` is a ctypes function pointer (untyped, as a
    ``CDLL`` attribute is) to a ``CFUNCTYPE`` thunk of :class:`_PySimState`'s method ``name``."""

    def __init__(self):
        self.state = _PySimState()
        self._thunks = {}
        table = {name: (ctypes.c_int, args) for name, args in SDK_FUNCTIONS.items()} | SIM_FUNCTIONS
        for name, (restype, argtypes) in table.items():
            self._thunks[name] = ctypes.CFUNCTYPE(restype, *argtypes)(getattr(self.state, name))

    def __getattr__(self, name):
        thunks = self.__dict__.get("_thunks", {})
        if name not in thunks:
            raise AttributeError(name)
        fn = ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(thunks[name], ctypes.c_void_p).value)
        setattr(self, name, fn)  # cached, as CDLL caches: argtypes set on it stay set
        return fn


def load_sim_library(backend: str = "auto"):
    """``(library, backend)`` for ``backend`` in {"auto", "c", "python"}, Sim* functions declared."""
    if backend not in ("auto", "c", "python"):
        raise InvalidParameter("backend", backend, "must be 'auto', 'c' or 'python'")
    if backend == "auto":
        backend = "c" if c_compiler() else "python"
    lib = ctypes.CDLL(str(build_sim_library())) if backend == "c" else PythonSimLibrary()
    table = SIM_FUNCTIONS | (_LAYOUT_FUNCTIONS if backend == "c" else {})
    for name, (restype, argtypes) in table.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, list(argtypes)
    return lib, backend


def _api_deg_s_to_model_rad_s(qdot_api_deg_s, sign: int) -> np.ndarray:
    """The derivative of the jaco2_api angle map: joint 1 times the sign, deg/s -> rad/s."""
    qdot = np.deg2rad(np.asarray(qdot_api_deg_s, np.float64))
    qdot[0] *= sign
    return qdot


def sim_model() -> mujoco.MjModel:
    """The ``jaco2`` model file (what ``load_model("jaco2")`` compiles) with gravity compensation on
    every body, counted against the actuators' torque limits (the arm's base compensates gravity), and
    the implicit-fast integrator its stiff velocity servos need (explicit Euler at 2 ms diverges).
    Gravity compensation is set on the spec: MuJoCo skips it in a model compiled without it."""
    spec = mujoco.MjSpec.from_file(str(model_path("jaco2")))
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    for body in spec.bodies[1:]:
        body.gravcomp = 1.0
    for joint in spec.joints:
        joint.actgravcomp = True
    return spec.compile()


class SimJaco2:
    """MuJoCo C of ``load_model("jaco2")`` behind a simulated SDK (see the module docstring).

    ``sdk`` is the :class:`KinovaSdk` to hand to :class:`hardware.jaco2.driver.Jaco2Driver`, with
    ``clock=sim.time_s``. ``q0_model_rad`` defaults to the park pose.
    """

    def __init__(self, q0_model_rad=None, *, backend="auto", joint1_sign=JACO2_JOINT1_SIGN,
                 watchdog_s=0.5, period_s=0.01, auto_step=True):  # fmt: skip
        self.lib, self.backend = load_sim_library(backend)
        self.sdk = KinovaSdk(self.lib)
        self.joint1_sign, self.period_s = joint1_sign, float(period_s)
        self.model = sim_model()
        self.data = mujoco.MjData(self.model)
        self._qadr = self.model.jnt_qposadr[self.model.actuator_trnid[:, 0]]
        self._dofadr = self.model.jnt_dofadr[self.model.actuator_trnid[:, 0]]
        q0 = park_pose("jaco2") if q0_model_rad is None else np.asarray(q0_model_rad, np.float64)
        self.data.qpos[self._qadr] = q0
        mujoco.mj_forward(self.model, self.data)
        limits = np.rad2deg(arm_limits(self.model).velocity_rad_s)
        self.hook_error: BaseException | None = None
        self._hook = STEP_HOOK(self._physics)  # keep a reference while the library may call it
        self.sdk.simulator = self  # the SDK a driver holds keeps the simulator (and its hook) alive
        self.lib.SimReset(_F7(*model_rad_to_api_deg(q0, joint1_sign)), _F7(*limits), watchdog_s,
                          self.period_s, int(auto_step))  # fmt: skip
        self.lib.SimSetHook(self._hook)

    def _physics(self, dt_s, cmd_deg_s, angles_deg, vel_deg_s) -> int:
        try:
            n = max(1, round(dt_s / self.model.opt.timestep))
            self.data.ctrl[:] = _api_deg_s_to_model_rad_s(cmd_deg_s[:N], self.joint1_sign)
            for _ in range(n):
                mujoco.mj_step(self.model, self.data)
            q_api = model_rad_to_api_deg(self.data.qpos[self._qadr], self.joint1_sign)
            qdot_api = np.rad2deg(self.data.qvel[self._dofadr])
            qdot_api[0] *= self.joint1_sign
            for i in range(N):  # ctypes pointers take item, not slice, assignment
                angles_deg[i], vel_deg_s[i] = float(q_api[i]), float(qdot_api[i])
            return 0
        except Exception as exc:  # reported to the SDK caller as UNKNOWN_ERROR (666)
            self.hook_error = exc
            return 1

    def advance(self, dt_s: float) -> None:
        """Run ``dt_s`` of simulated time, one control period at a time, with no SDK reading."""
        for _ in range(round(dt_s / self.period_s)):
            if self.lib.SimStep(self.period_s) != NO_ERROR_KINOVA:
                raise DriverError(f"simulated physics step failed: {self.hook_error!r}")

    def time_s(self) -> float:
        return float(self.lib.SimTime())

    @property
    def q_model_rad(self) -> np.ndarray:
        return self.data.qpos[self._qadr].copy()

    @property
    def qdot_model_rad_s(self) -> np.ndarray:
        return self.data.qvel[self._dofadr].copy()

    def last_point_api_deg_s(self) -> np.ndarray:
        out = _F7()
        self.lib.SimLastPoint(out)
        return np.array(out, np.float64)

    def fingers_api(self) -> np.ndarray:
        """(3,) the simulated finger positions, SDK units (0 open, :data:`FINGER_MAX` closed)."""
        out = _F3()
        self.lib.SimFingers(out)
        return np.array(out, np.float64)

    def finger_point_units_s(self) -> np.ndarray:
        """(3,) the finger velocities of the last accepted point, units/s (0 for HAND_NOMOVEMENT)."""
        out = _F3()
        self.lib.SimFingerPoint(out)
        return np.array(out, np.float64)

    def set_fingers_api(self, fingers) -> None:
        """Overwrite the simulated finger positions (SDK units; not clamped here)."""
        self.lib.SimSetFingers(_F3(*np.asarray(fingers, np.float64)))

    def point_count(self) -> int:
        return int(self.lib.SimPointCount())

    def erase_count(self) -> int:
        return int(self.lib.SimEraseCount())

    def flags(self) -> dict[str, bool]:
        f = int(self.lib.SimFlags())
        return {"api": bool(f & 1), "control": bool(f & 2), "angular": bool(f & 4)}

    def set_error(self, function: str, code: int) -> None:
        """Make SDK ``function`` return ``code`` from now on (``NO_ERROR_KINOVA`` clears it)."""
        if not self.lib.SimSetError(function.encode(), int(code)):
            raise InvalidParameter("function", function, f"must be one of {sorted(SDK_FUNCTIONS)}")

    def set_angles_api_deg(self, q_api_deg) -> None:
        """Overwrite the angles the SDK reports (until the next physics step), e.g. with NaN."""
        self.lib.SimSetAngles(_F7(*np.asarray(q_api_deg, np.float64)))

    def layout(self) -> dict[str, int]:
        """The C compiler's ``sizeof``/``offsetof`` table of ``sim_sdk.c`` (C backend only)."""
        if self.backend != "c":
            raise DriverError("the struct layout table exists only in the compiled C backend")
        count = self.lib.SimLayoutCount()
        return {self.lib.SimLayoutName(i).decode(): int(self.lib.SimLayoutValue(i)) for i in range(count)}
