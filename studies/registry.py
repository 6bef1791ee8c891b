"""The study registry: every paper figure, table or parameter study, by name."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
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
    run: Callable[[int, int, Path, Document], str]
    kind: str  # the parameter-file kind it takes (bcijax.documents.KINDS)

    def defaults(self) -> Document:
        """The study's default parameter document."""
        from bcijax import documents

        return documents.defaults(self.kind)


class UnknownStudy(BcijaxError):
    """No study of that name is registered."""


STUDIES: dict[str, Study] = {}


def register(name: str, description: str, default_trials: int = 1, *, kind: str):
    """Decorator: register ``run(trials, seed, out_dir, params) -> str`` under ``name``, taking
    parameter files of ``kind``."""

    def wrap(run: Callable[[int, int, Path, Document], str]) -> Callable[[int, int, Path, Document], str]:
        if name in STUDIES:
            raise ValueError(f"study {name!r} is registered twice")
        STUDIES[name] = Study(name, description, default_trials, run, kind)
        return run

    return wrap


def get(name: str) -> Study:
    """The study called ``name``; :class:`UnknownStudy` lists the registered names otherwise."""
    try:
        return STUDIES[name]
    except KeyError:
        raise UnknownStudy(f"no study named {name!r}; registered: {', '.join(sorted(STUDIES))}") from None
