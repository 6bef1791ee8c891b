"""ctypes binding of the Kinova Gen2 (Jaco2) USB command-layer SDK, ``Kinova.API.USBCommandLayerUbuntu.so``.

Struct layouts follow ``KinovaTypes.h`` and the exported functions follow
``Kinova.API.USBCommandLayerUbuntu.h`` (both in Kinovarobotics/kinova-ros, ``kinova_driver/include/kinova``);
docs/jaco2-sdk.md lists every fact used here with its source. Only the functions the real-time driver
needs are declared. Every call's return code is checked: anything but ``NO_ERROR_KINOVA`` (1) raises
:class:`hardware.driver.DriverError` naming the function and the code.

The same :class:`KinovaSdk` binds the vendor library and the simulated SDK of :mod:`hardware.jaco2.sim`
(a C library with the same function table, or its pure-Python stand-in reached through ctypes function
pointers), so the driver's code path is the same on the arm and in simulation.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from bcijax.hardware.driver import DriverError

#: The library file name kinova-ros loads with ``dlopen`` (``kinova_api.h``, ``KINOVA_USB_LIBRARY``).
KINOVA_USB_LIBRARY = "Kinova.API.USBCommandLayerUbuntu.so"

#: Success code of every SDK function (``Kinova.API.CommLayerUbuntu.h``).
NO_ERROR_KINOVA = 1

#: Error codes with a meaning in the public headers (CommLayer and USBCommandLayer).
ERROR_CODES = {
    666: "UNKNOWN_ERROR",
    1001: "ERROR_LOAD_USB_LIBRARY",
    1015: "USB access failed (kinova-ros README, virtualised USB)",
    2001: "ERROR_INIT_API",
    2002: "ERROR_LOAD_COMM_DLL",
    2003: "JACO_NACK_FIRST",
    2004: "JACO_COMM_FAILED",
    2005: "JACO_NACK_NORMAL",
    2006: "ERROR_INIT_COMM_METHOD",
    2100: "ERROR_INVALID_PARAM",
    2101: "ERROR_API_NOT_INITIALIZED",
}

# POSITION_TYPE (KinovaTypes.h)
NOMOVEMENT_POSITION = 0
CARTESIAN_POSITION = 1
ANGULAR_POSITION = 2
CARTESIAN_VELOCITY = 7
ANGULAR_VELOCITY = 8

# HAND_MODE (KinovaTypes.h, implicit values from 0)
HAND_NOMOVEMENT = 0
POSITION_MODE = 1
VELOCITY_MODE = 2

N_ACTUATORS = 7
N_FINGERS = 3


class AngularInfo(ctypes.Structure):
    """One float per actuator; deg or deg/s depending on the call."""

    _fields_ = [(f"Actuator{i}", ctypes.c_float) for i in range(1, N_ACTUATORS + 1)]


class CartesianInfo(ctypes.Structure):
    """End-effector pose (m, rad) or twist (m/s, rad/s)."""

    _fields_ = [(n, ctypes.c_float) for n in ("X", "Y", "Z", "ThetaX", "ThetaY", "ThetaZ")]


class FingersPosition(ctypes.Structure):
    _fields_ = [(f"Finger{i}", ctypes.c_float) for i in (1, 2, 3)]


class AngularPosition(ctypes.Structure):
    _fields_ = [("Actuators", AngularInfo), ("Fingers", FingersPosition)]


class Limitation(ctypes.Structure):
    _fields_ = [
        (n, ctypes.c_float)
        for n in (
            "speedParameter1",
            "speedParameter2",
            "speedParameter3",
            "forceParameter1",
            "forceParameter2",
            "forceParameter3",
            "accelerationParameter1",
            "accelerationParameter2",
            "accelerationParameter3",
        )
    ]


class UserPosition(ctypes.Structure):
    _fields_ = [
        ("Type", ctypes.c_int),  # POSITION_TYPE (a C enum: int-sized)
        ("Delay", ctypes.c_float),  # s, only for TIME_DELAY
        ("CartesianPosition", CartesianInfo),
        ("Actuators", AngularInfo),
        ("HandMode", ctypes.c_int),  # HAND_MODE
        ("Fingers", FingersPosition),
    ]


class TrajectoryPoint(ctypes.Structure):
    _fields_ = [
        ("Position", UserPosition),
        ("LimitationsActive", ctypes.c_int),
        ("SynchroType", ctypes.c_int),
        ("Limitations", Limitation),
    ]


#: name -> argtypes of every SDK function the driver uses; every one returns ``int``.
SDK_FUNCTIONS: dict[str, tuple] = {
    "InitAPI": (),
    "CloseAPI": (),
    "StartControlAPI": (),
    "StopControlAPI": (),
    "SetAngularControl": (),
    "EraseAllTrajectories": (),
    "SendBasicTrajectory": (TrajectoryPoint,),  # by value
    "SendAdvanceTrajectory": (TrajectoryPoint,),  # by value
    "GetAngularPosition": (ctypes.POINTER(AngularPosition),),  # C++ reference = pointer
    "GetAngularCommand": (ctypes.POINTER(AngularPosition),),
    "GetAngularVelocity": (ctypes.POINTER(AngularPosition),),
}


def angular_info_to_array(info: AngularInfo) -> np.ndarray:
    """(7,) float64 copy of ``Actuator1..7``."""
    return np.array([getattr(info, f"Actuator{i}") for i in range(1, N_ACTUATORS + 1)], np.float64)


def fingers_to_array(fingers: FingersPosition) -> np.ndarray:
    """(3,) float64 copy of ``Finger1..3``."""
    return np.array([getattr(fingers, f"Finger{i}") for i in range(1, N_FINGERS + 1)], np.float64)


def angular_velocity_point(qdot_api_deg_s: np.ndarray, finger_velocity=None) -> TrajectoryPoint:
    """A zeroed ``TrajectoryPoint`` (as kinova-ros ``setJointVelocities`` builds it) with
    ``Position.Type = ANGULAR_VELOCITY`` and the (7,) API deg/s in ``Position.Actuators``.

    ``finger_velocity``: None (``HandMode = HAND_NOMOVEMENT``, fingers zero: they do not move) or (3,)
    finger velocities in finger position units per second (``HandMode = VELOCITY_MODE``, the values in
    ``Position.Fingers``; see docs/jaco2-sdk.md on what the arm makes of them)."""
    point = TrajectoryPoint()  # ctypes zero-fills
    point.Position.Type = ANGULAR_VELOCITY
    point.Position.HandMode = HAND_NOMOVEMENT
    for i, v in enumerate(np.asarray(qdot_api_deg_s, np.float64), start=1):
        setattr(point.Position.Actuators, f"Actuator{i}", float(v))
    if finger_velocity is not None:
        point.Position.HandMode = VELOCITY_MODE
        for i, v in enumerate(np.asarray(finger_velocity, np.float64), start=1):
            setattr(point.Position.Fingers, f"Finger{i}", float(v))
    return point


def describe_code(code: int) -> str:
    return ERROR_CODES.get(int(code), "undocumented code")


class KinovaSdk:
    """The SDK functions of ``lib`` (a ``ctypes.CDLL`` or any object whose attributes are ctypes function
    pointers), with argtypes/restype declared and every return code checked.

    Raises :class:`DriverError` when ``lib`` lacks one of :data:`SDK_FUNCTIONS`.
    """

    def __init__(self, lib: object):
        self.lib = lib
        self._fn = {}
        for name, argtypes in SDK_FUNCTIONS.items():
            try:
                fn = getattr(lib, name)
            except AttributeError as exc:
                raise DriverError(f"the Kinova SDK library {lib!r} does not export {name}") from exc
            fn.argtypes = list(argtypes)
            fn.restype = ctypes.c_int
            self._fn[name] = fn

    @classmethod
    def load(cls, path: str | Path = KINOVA_USB_LIBRARY) -> KinovaSdk:
        """Load the shared library at ``path`` (default: the vendor name, found by the dynamic loader)."""
        try:
            lib = ctypes.CDLL(str(path))
        except OSError as exc:
            raise DriverError(f"cannot load the Kinova SDK library {str(path)!r}: {exc}") from exc
        return cls(lib)

    def call(self, name: str, *args) -> None:
        """Call ``name``; raise :class:`DriverError` unless it returns ``NO_ERROR_KINOVA``."""
        code = self._fn[name](*args)
        if code != NO_ERROR_KINOVA:
            why = describe_code(code)
            raise DriverError(f"{name} returned {code} ({why}); expected NO_ERROR_KINOVA = {NO_ERROR_KINOVA}")

    def init_api(self) -> None:
        self.call("InitAPI")

    def close_api(self) -> None:
        self.call("CloseAPI")

    def start_control_api(self) -> None:
        self.call("StartControlAPI")

    def stop_control_api(self) -> None:
        self.call("StopControlAPI")

    def set_angular_control(self) -> None:
        self.call("SetAngularControl")

    def erase_all_trajectories(self) -> None:
        self.call("EraseAllTrajectories")

    def send_basic_trajectory(self, point: TrajectoryPoint) -> None:
        self.call("SendBasicTrajectory", point)

    def _get(self, name: str) -> np.ndarray:
        out = AngularPosition()
        self.call(name, ctypes.byref(out))
        return angular_info_to_array(out.Actuators)

    def get_angular_position(self) -> np.ndarray:
        """(7,) measured joint angles, API convention, deg."""
        return self._get("GetAngularPosition")

    def get_angular_position_and_fingers(self) -> tuple[np.ndarray, np.ndarray]:
        """One ``GetAngularPosition``: (7,) joint angles, API deg, and (3,) finger positions, SDK units
        (0 open, about 6800 closed)."""
        out = AngularPosition()
        self.call("GetAngularPosition", ctypes.byref(out))
        return angular_info_to_array(out.Actuators), fingers_to_array(out.Fingers)

    def get_angular_command(self) -> np.ndarray:
        """(7,) the command the arm is executing (deg/s in angular-velocity control)."""
        return self._get("GetAngularCommand")

    def get_angular_velocity(self) -> np.ndarray:
        """(7,) reported joint velocities, deg/s (see docs/jaco2-sdk.md on firmware that halves them)."""
        return self._get("GetAngularVelocity")
