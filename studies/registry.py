"""The study registry: every paper figure, table or parameter study, by name."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

from bcijax.errors import BcijaxError

if TYPE_CHECKING:
    from bcijax.documents import Document


class Study(NamedTuple):
    """A registered study. ``run(trials, seed, out_dir, params) -> summary`` writes its figures and
    tables; ``params`` is a :class:`~bcijax.documents.Document` of the study's ``kind`` (the kind's
    defaults unless ``--params FILE`` names one)."""

    name: str
    description: str
    default_trials: int  # trials at the default size (1 for single-run figures)
    run: Callable[..., str]
    kind: str  # the parameter-file kind it takes (bcijax.documents.KINDS)
    plants: tuple[str, ...] = ("kinematic",)  # the plants it runs on (PLANTS); run(..., plant=) if several
    expected_s: float = 10.0  # s at the default size on the 2-core machine, cold: the main job starts the
    # longest first (a run's own times, out/study_times.csv, replace it from the second run on)
    full_trials: int | None = None  # trials at the full size (``--full``: the paper's or the former
    # default where the main job's default is smaller); None: the default size is the full size

    @property
    def full(self) -> int:
        """Trials at the full size (``bcijax study run NAME --full``)."""
        return self.default_trials if self.full_trials is None else self.full_trials

    def defaults(self) -> Document:
        """The study's default parameter document."""
        from bcijax import documents

        return documents.defaults(self.kind)


#: The plants a study can run its arm on: the kinematic integrator, MuJoCo C host-stepped
#: (bcijax.sim.host_stepped), MJX in the graph (bcijax.sim.mjx_plant).
PLANTS = ("kinematic", "mujoco", "mjx")


class UnknownStudy(BcijaxError):
    """No study of that name is registered."""


STUDIES: dict[str, Study] = {}


def register(
    name: str,
    description: str,
    default_trials: int = 1,
    *,
    kind: str,
    plants=("kinematic",),
    expected_s: float = 10.0,
    full_trials: int | None = None,
):
    """Decorator: register ``run(trials, seed, out_dir, params) -> str`` under ``name``, taking
    parameter files of ``kind``; a study with several ``plants`` (of :data:`PLANTS`) is called with
    ``plant=`` one of them. ``expected_s`` orders the main job (:attr:`Study.expected_s`);
    ``full_trials`` is the size ``--full`` runs (:attr:`Study.full`)."""
    if not set(plants) <= set(PLANTS):
        raise ValueError(f"study {name!r}: plants must be among {PLANTS}, not {plants}")

    def wrap(run: Callable[..., str]) -> Callable[..., str]:
        if name in STUDIES:
            raise ValueError(f"study {name!r} is registered twice")
        STUDIES[name] = Study(
            name, description, default_trials, run, kind, tuple(plants), float(expected_s), full_trials
        )
        return run

    return wrap


def get(name: str) -> Study:
    """The study called ``name``; :class:`UnknownStudy` lists the registered names otherwise."""
    try:
        return STUDIES[name]
    except KeyError:
        raise UnknownStudy(f"no study named {name!r}; registered: {', '.join(sorted(STUDIES))}") from None
