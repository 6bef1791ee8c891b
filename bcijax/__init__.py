"""bcijax: JAX-vectorised BCI shared control of 7-DOF robot arms.

Subpackages: :mod:`bcijax.filters` (MI evidence filters), :mod:`bcijax.users` (synthetic users),
:mod:`bcijax.robots` (MJCF models and limits), :mod:`bcijax.ik` (kinematics and set-based IK),
:mod:`bcijax.policies` (shared-control policies: pick and place, ErrP goal inference), :mod:`bcijax.sim`
(plants, pick-and-place trials, ErrP episodes, the WAM reaching task).
Modules: :mod:`bcijax.commands`, :mod:`bcijax.protocols`, :mod:`bcijax.metrics`, :mod:`bcijax.stats`,
:mod:`bcijax.batch`, :mod:`bcijax.errors`.
"""

from bcijax import filters, users
from bcijax.batch import map_chunked, map_pooled, use_cpu_cores
from bcijax.commands import REST, Command
from bcijax.errors import BcijaxError, InvalidParameter, InvalidProbability, check_probabilities
from bcijax.metrics import CommandMetrics, command_metrics
from bcijax.protocols import GILLINI_SEQUENCE, GILLINI_SEQUENCE_WITH_REST, intentions_from_segments

__version__ = "0.1.0"

__all__ = [
    "GILLINI_SEQUENCE",
    "GILLINI_SEQUENCE_WITH_REST",
    "REST",
    "BcijaxError",
    "Command",
    "CommandMetrics",
    "InvalidParameter",
    "InvalidProbability",
    "check_probabilities",
    "command_metrics",
    "filters",
    "intentions_from_segments",
    "map_chunked",
    "map_pooled",
    "use_cpu_cores",
    "users",
]
