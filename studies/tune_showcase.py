"""``tune-errp`` and ``tune-cascade``: CMA-ES tuning runs (:mod:`bcijax.tuning.es`) as registered studies.

- ``tune-errp``: tau and p_c of the ErrP goal inference (seed 001) for the seed's mean online user
  (the ``errp`` document's user: :data:`bcijax.papers.jaquier.MEAN`), fewest actions to converge
  subject to a wrong-goal rate of at most 5% (objective ``errp-episode``: a random start and goal per
  episode on the 5 x 5 grid). Start: the seed's tau 1, p_c 0.9.
- ``tune-cascade``: both cascade filters' gain ``chi`` and command threshold (eq. 4) on the
  closed-loop pick and place (objective ``pick-place``, kinematic Jaco2, the default MI user), the
  shortest restricted mean completion time (``time_capped_s``: the time of a completed run, the 120 s
  limit for a run that is not completed, i.e. the area under the survival curve up to the limit). It
  rewards fewer failures and faster runs together and is far less noisy than the failure rate alone
  at the dozen trials per candidate a few minutes allow. Start: the seed's parameters (section III.B).

The study's parameter file (``--params``) is the base document; the study's ``trials`` is the number
of trials per candidate evaluation, and the re-evaluations and the hold-out scale with it. Each
writes the tuning run's folder (history, convergence figure, held-out start-vs-tuned table with 95%
CIs, ``best.toml``) and a copy of the tuned file as ``tuned.toml``, a file every study of the same
kind and the robot loop load with ``--params``.
``tune-errp`` runs a second search with the greedy strategy's exploration probability ``epsilon``
tuned as well (``tuning-epsilon/``, ``tuned-epsilon.toml``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from bcijax import documents
from bcijax.studies.output import save_table
from bcijax.studies.registry import register
from bcijax.sweeps import spec as specs
from bcijax.sweeps.objectives import PICK_PLACE_CHUNK
from bcijax.tuning import es

ERRP_SPEC = {
    "objective": "errp-episode",
    "seed": 0,
    "chunk": 500,
    "vary": {
        "inference.tau": {"lo": 0.1, "hi": 10.0, "log": True},
        "inference.conv_p": {"lo": 0.6, "hi": 0.99},
    },
    "tune": {
        "minimize": "n_actions",
        "constraints": [{"metric": "wrong_goal", "max": 0.05}],
        "generations": 12,
        "population": 10,
        "reeval_trials": 1000,
        "holdout_trials": 4000,
    },
}

CASCADE_LEAVES = ("chi", "command_threshold")
CASCADE_BOUNDS = {
    "chi": (0.25, 4.0, True),
    "command_threshold": (0.15, 0.45, False),
}
CASCADE_SPEC = {
    "objective": "pick-place",
    "seed": 0,
    "chunk": PICK_PLACE_CHUNK,  # a generation (6 x 8 runs) is one chunk, compiled as the calibration's
    "vary": {
        f"cascade.{f}.{leaf}": {
            "lo": CASCADE_BOUNDS[leaf][0],
            "hi": CASCADE_BOUNDS[leaf][1],
            "log": CASCADE_BOUNDS[leaf][2],
        }
        for f in ("direction", "sense")
        for leaf in CASCADE_LEAVES
    },
    "tune": {
        "minimize": "time_capped_s",
        "generations": 5,
        "population": 6,
        "reeval_trials": 24,  # two points x 24: one chunk (at 8 trials per candidate)
        "holdout_trials": 48,  # two points x 48: two chunks
    },
}


#: the trials per evaluation their [tune] tables' sizes are for (the full size, --full); the main job's
#: defaults are DEFAULT_TRIALS, the re-evaluations and hold-outs scaled with them
FULL_TRIALS = {"tune-errp": 400, "tune-cascade": 8}
DEFAULT_TRIALS = {"tune-errp": 400, "tune-cascade": 4}
#: tune-errp's second run: the greedy strategy's exploration probability tuned as well
ERRP_EPSILON = {"inference.epsilon": {"lo": 0.0, "hi": 0.5}}


def sized(raw: dict, name: str, trials: int, seed: int, doc: documents.Document, tag: str = "") -> specs.Spec:
    """The tuning spec of ``raw`` at ``trials`` per evaluation; the re-evaluations and the hold-out are
    sized in proportion (the ``[tune]`` table's sizes are for :data:`FULL_TRIALS`), and a generation
    fits in one chunk (at a small size the chunk shrinks with it: no padding to compute)."""
    full = FULL_TRIALS[name]
    tune = dict(raw["tune"])
    for key in ("reeval_trials", "holdout_trials"):
        tune[key] = max(1, round(tune[key] * trials / full))
    chunk = min(raw["chunk"], tune["population"] * trials)
    raw = {**raw, "tune": tune, "chunk": chunk, "trials": trials, "seed": seed}
    return specs.parse(raw, f"<study {name}{tag}>", base=doc)


def _run(
    raw: dict, name: str, trials: int, out: Path, doc: documents.Document, seed: int, tag: str = ""
) -> str:
    """One tuning run of :func:`sized` ``raw``; writes its folder, the tuned file and the hold-out."""
    spec = sized(raw, name, trials, seed, doc, tag)
    folder = out / f"tuning{tag}"
    shutil.rmtree(folder, ignore_errors=True)  # a study recomputes (bcijax tune resumes)
    result = es.tune_cmaes(spec, folder)
    shutil.copyfile(result.out / "best.toml", out / f"tuned{tag}.toml")
    save_table(result.holdout, out, f"holdout{tag}")
    return result.summary


@register(
    "tune-errp",
    "CMA-ES on tau and p_c: fewest ErrP actions with a wrong-goal rate <= 5% (seed 001 mean online user)",
    default_trials=DEFAULT_TRIALS["tune-errp"],
    kind="errp",
    expected_s=60.0,
)
def run_errp(trials: int, seed: int, out: Path, params: documents.Document) -> str:
    main = _run(ERRP_SPEC, "tune-errp", trials, out, params, seed)
    wider = {**ERRP_SPEC, "vary": {**ERRP_SPEC["vary"], **ERRP_EPSILON}}
    second = _run(wider, "tune-errp", trials, out, params, seed, tag="-epsilon")
    return f"tau, p_c: {main} | tau, p_c, epsilon: {second}"


@register(
    "tune-cascade",
    "CMA-ES on both cascade filters (chi, threshold): shortest restricted mean pick-and-place time",
    default_trials=DEFAULT_TRIALS["tune-cascade"],
    kind="pick-place",
    expected_s=60.0,
    full_trials=FULL_TRIALS["tune-cascade"],
)
def run_cascade(trials: int, seed: int, out: Path, params: documents.Document) -> str:
    return _run(CASCADE_SPEC, "tune-cascade", trials, out, params, seed)
