"""The Kinova Jaco2 (Gen2 SDK) driver and its simulated SDK; see docs/jaco2-sdk.md.

- :mod:`hardware.jaco2.sdk`: ctypes structs and the checked binding :class:`KinovaSdk`.
- :mod:`hardware.jaco2.driver`: :class:`Jaco2Driver`, the :class:`hardware.driver.Driver` of the loop.
- :mod:`hardware.jaco2.sim`: :class:`SimJaco2`, the same function table (C library or Python stand-in)
  driving MuJoCo C physics of the jaco2 model.
"""

from bcijax.hardware.jaco2.driver import Jaco2Driver as Jaco2Driver
from bcijax.hardware.jaco2.driver import model_rad_s_to_api_deg_s as model_rad_s_to_api_deg_s
from bcijax.hardware.jaco2.sdk import KINOVA_USB_LIBRARY as KINOVA_USB_LIBRARY
from bcijax.hardware.jaco2.sdk import NO_ERROR_KINOVA as NO_ERROR_KINOVA
from bcijax.hardware.jaco2.sdk import KinovaSdk as KinovaSdk
from bcijax.hardware.jaco2.sim import SimJaco2 as SimJaco2
