"""Parameter sweeps: a spec (objective, base parameters, varied leaves, design) run as resumable,
chunked, vmapped batches of synthetic trials, locally or on a Dask cluster."""

from bcijax.sweeps.objectives import OBJECTIVES, Objective
from bcijax.sweeps.runner import LocalExecutor, Plan, SweepMismatch, SweepResult, plan, run_sweep
from bcijax.sweeps.spec import Spec, load, parse

__all__ = [
    "OBJECTIVES",
    "LocalExecutor",
    "Objective",
    "Plan",
    "Spec",
    "SweepMismatch",
    "SweepResult",
    "load",
    "parse",
    "plan",
    "run_sweep",
]
