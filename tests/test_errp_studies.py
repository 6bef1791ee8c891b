"""The jaquier studies' measures and labels, against hand-built episode tables and known outcomes."""

import numpy as np
import pandas as pd
import pytest

from bcijax import documents
from bcijax.papers import jaquier
from bcijax.studies import jaquier_figs, jaquier_table2


def test_table2_counts_actions_over_reached_targets_and_keeps_capped_episodes():
    """Two reached targets (10, 20 actions), one wrong goal (5), one capped episode (300): by hand."""
    table = pd.DataFrame(
        {
            "converged": [True, True, True, False],
            "success": [True, True, False, False],
            "n_actions": [10, 20, 5, 300],
        }
    )
    s = jaquier_table2.summarise(table, max_actions=300)
    assert s["actions_mean"] == 15.0 and s["actions_std"] == pytest.approx(np.std([10, 20], ddof=1))
    assert s["wrong_goal"] == 0.25 and s["wrong_goal_actions_mean"] == 5.0
    assert s["capped"] == 0.25
    assert s["actions_restricted_mean"] == pytest.approx((10 + 20 + 5 + 300) / 4)
    assert s["actions_median"] == 10.0  # Kaplan-Meier: S = 2/4 after 5, 10 (np.median would say 15)
    assert s["actions_restricted_mean_lo"] < s["actions_restricted_mean"] < s["actions_restricted_mean_hi"]
    assert s["success"] == 0.5
    mostly_capped = table.assign(converged=[True, False, False, False], success=[True, False, False, False])
    assert np.isnan(jaquier_table2.summarise(mostly_capped)["actions_median"])  # fewer than half converged


def test_fig10_says_what_a_fallback_run_did(tmp_path):
    """A chance-level user (51% / 50%) never converges within the cap: the summary must not call the run
    shown "converged on (4;5)"; a perfect decoder's run does converge there."""
    chance = jaquier.Subject(0.51, 0.50, np.nan, np.nan, 0, 0, 0, 0)
    perfect = jaquier.Subject(1.0, 1.0, np.nan, np.nan, 0, 0, 0, 0)
    doc = documents.defaults("errp")
    summary = jaquier_figs.fig10(1, 0, tmp_path, doc, subjects={"chance": chance, "perfect": perfect})
    chance_text, perfect_text = summary.split(" | ")
    assert chance_text.startswith("chance: none of 16 runs reached (4;5)")
    assert f"did not converge within {jaquier.MAX_ACTIONS} actions" in chance_text
    assert perfect_text.startswith("perfect: converged on (4;5) after")
    post = pd.read_csv(tmp_path / "fig10_posteriors.csv")
    assert (post[post.subject == "chance"].step.max()) == jaquier.MAX_ACTIONS
