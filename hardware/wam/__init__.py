"""The Barrett WAM over CAN: the puck protocol (:mod:`.puck`), the low-level driver (:mod:`.can_driver`)
and a simulated WAM on a python-can virtual bus (:mod:`.emulator`). Facts and sources: docs/wam-can.md.

The 500 Hz servo that wraps :class:`WamCan` into the loop's driver interface is :mod:`.servo`.
"""

from bcijax.hardware.wam.can_driver import WamCan as WamCan
from bcijax.hardware.wam.emulator import WamEmulator as WamEmulator
from bcijax.hardware.wam.puck import PuckFrameError as PuckFrameError
from bcijax.hardware.wam.puck import Transmission as Transmission
from bcijax.hardware.wam.puck import transmission as transmission
from bcijax.hardware.wam.servo import TorqueServo as TorqueServo
