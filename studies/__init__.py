"""Named studies, one per paper figure/table or parameter study, run by ``bcijax study run NAME``."""

from bcijax.studies import (  # noqa: F401  (registration)
    gillini_fig1,
    gillini_fig3_fig4,
    gillini_fig7,
    gillini_filter_stats,
    gillini_table1,
    gillini_table1_calibrated,
    ik_safety,
    jaquier_figs,
    jaquier_sweep,
    jaquier_table2,
    jaquier_table2_calibrated,
    jaquier_wam,
    tune_showcase,
)
from bcijax.studies.registry import STUDIES, Study, UnknownStudy, get, register

__all__ = ["STUDIES", "Study", "UnknownStudy", "get", "register"]
