"""``errp-table2`` (the seed's online protocol with the online accuracies' counts) and the study
``jaquier-table2-calibrated``, against the logged episode, closed forms and the calibration core.

One batch size (:data:`N`) for every direct call of the trial and one ``trials`` for every fit, so the
module compiles the trial twice (directly and through the sweep runner)."""

from __future__ import annotations

import jax
import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from bcijax import documents
from bcijax.papers import jaquier
from bcijax.sim import errp as ee
from bcijax.studies import jaquier_table2_calibrated as st
from bcijax.sweeps import errp_protocol, objectives
from bcijax.sweeps import spec as specs
from bcijax.tuning import calibrate as cb
from bcijax.users import errp_user

DOC = documents.defaults("errp")
N = 512  # runs of every direct call
TRIALS = 48  # runs per candidate of every fit


@pytest.fixture(scope="module")
def trial():
    """``jit(vmap(errp-table2 trial))`` of the default document, with the user as an argument."""
    f = jax.jit(jax.vmap(objectives.get("errp-table2").build(DOC), in_axes=(None, 0)))

    def run(user, seed=0):
        keys = jax.random.split(jax.random.PRNGKey(seed), N)
        out = jax.device_get(f(DOC.params._replace(user=user), keys))
        return keys, {k: np.asarray(v) for k, v in out.items()}

    return run


def _user(tpr, tnr, confidence=1.0, assessment_error=0.0, calibration="calibrated"):
    return errp_user.errp_user_params(
        tpr, tnr, assessment_error=assessment_error, confidence=confidence, calibration=calibration
    )


def test_counts_equal_a_numpy_count_of_the_logged_episode(trial):
    """For 24 runs of a lopsided user who misjudges 10% of the actions: the runs' actions, outcome and
    the four counts (true labels, the decoder's p >= 0.5) equal a NumPy count over
    ``online_episode``'s log of the same goal, start and key (true labels, not the perceived ones)."""
    user = _user(0.909, 0.4, confidence=1.5, assessment_error=0.1)
    keys, out = trial(user, seed=5)
    config = ee.EpisodeConfig(n=5, max_actions=DOC.config["max_actions"], log=True)
    tabs = ee.tables(config, DOC.params.inference)
    run = ee.episode_fn(config)
    for i in range(24):
        k_target, k_run, _ = jax.random.split(keys[i], 3)
        _, goal, start = errp_protocol.draw_target(5, k_target)
        assert (int(goal), int(start)) == (out["goal"][i], out["start"][i])
        r, log = run(DOC.params.inference, user, tabs, int(goal), int(start), k_run)
        active, correct = np.asarray(log.active), np.asarray(log.correct)
        said = np.asarray(log.decoder_p) >= 0.5
        assert out["n_actions"][i] == active.sum() == int(r.n_actions)
        assert out["success"][i] == bool(r.success) and out["converged"][i] == bool(r.converged)
        assert out["wrong_goal"][i] == (bool(r.converged) and not bool(r.success))
        assert out["correct_actions"][i] == np.sum(active & correct)
        assert out["correct_hits"][i] == np.sum(active & correct & said)
        assert out["error_actions"][i] == np.sum(active & ~correct)
        assert out["error_hits"][i] == np.sum(active & ~correct & ~said)


def test_targets_follow_the_seeds_protocol():
    """Over 8,000 keys: the fixed targets (4;5) and (2;2) from (4;2) each a quarter of the runs, a
    self-chosen target from the centre (3;3) otherwise, uniform over the 24 other cells."""
    keys = jax.random.split(jax.random.PRNGKey(1), 8000)
    c, g, s = (np.asarray(a) for a in jax.vmap(lambda k: errp_protocol.draw_target(5, k))(keys))
    for value, p in zip(range(3), errp_protocol.CONDITION_P, strict=True):
        assert abs(np.mean(c == value) - p) < 4 * np.sqrt(p * (1 - p) / len(c))
    assert np.all(g[c == 0] == 3 * 5 + 4) and np.all(g[c == 1] == 1 * 5 + 1)
    assert np.all(s[c < 2] == 3 * 5 + 1) and np.all(s[c == 2] == 2 * 5 + 2)
    chosen = g[c == 2]
    assert np.all(chosen != 12)
    counts = np.bincount(chosen, minlength=25)[np.arange(25) != 12]
    assert sps.chisquare(counts).pvalue > 1e-3


def test_pooled_accuracies_and_probes_are_the_decoders_rates(trial):
    """Pooled over 512 runs, the measured accuracies are the decoder's rates in closed form: both
    ``Phi(d / 2)`` for a calibrated decoder (s1), the configured 90.9% / 40.0% for a reported one (s4);
    so are the probes' means. The per-run ratio is biased upwards (runs stop sooner when the decoder
    was right), which is why the study pools."""
    d = sps.norm.ppf(0.793) + sps.norm.ppf(0.688)
    for user, (tpr, tnr) in (
        (_user(0.793, 0.688), (sps.norm.cdf(d / 2),) * 2),
        (_user(0.909, 0.4, calibration="reported"), (0.909, 0.4)),
    ):
        _, out = trial(user)
        for label, rate in (("correct", tpr), ("error", tnr)):
            hits, n = out[f"{label}_hits"].sum(), out[f"{label}_actions"].sum()
            assert abs(hits / n - rate) < 4 * np.sqrt(rate * (1 - rate) / n)
            probe = out[f"decoder_{'tpr' if label == 'correct' else 'tnr'}"]
            assert abs(probe.mean() - rate) < 4 * np.sqrt(rate * (1 - rate) / (N * errp_protocol.PROBES))
    _, out = trial(_user(0.793, 0.688))
    per_run = np.mean(out["correct_hits"] / out["correct_actions"])
    assert per_run > out["correct_hits"].sum() / out["correct_actions"].sum() + 0.01


def test_seed_counts_by_hand():
    """s1: 4 targets x 47 actions = 188, 94 per label, 75 = round(0.793 x 94), 65 = round(0.688 x 94);
    s4: 3 x 33 = 99 (its failed run left out), 50 and 49, 45 = round(45.45), 20 = round(19.6)."""
    assert st.seed_counts(jaquier.SUBJECTS["s1"]) == (188, 75, 94, 65, 94)
    assert st.seed_counts(jaquier.SUBJECTS["s4"]) == (99, 45, 50, 20, 49)
    obs = st.observed(jaquier.SUBJECTS["s4"])
    assert [c.metric for c in obs] == ["decoder_tpr", "decoder_tnr", "n_actions"]
    assert obs[2] == cb.Sample("actions", "n_actions", 33.0, 6.0, 3, "success")
    assert st.held_out(jaquier.SUBJECTS["s4"]) == (cb.Proportion("reached", "success", 3, 4),)


def _history(rng, rows=40):
    """A fit's history by hand: random statistics; a sample component with no spread, with too few
    values, with none."""
    h = pd.DataFrame(
        {
            "user.tpr": rng.uniform(0.6, 0.9, rows),
            "user.tnr": rng.uniform(0.5, 0.9, rows),
            "user.confidence": rng.uniform(0.3, 3, rows),
            "online_tpr.events": rng.uniform(20, 180, rows),
            "online_tpr.N": np.full(rows, 200.0),
            "online_tnr.events": rng.uniform(20, 180, rows),
            "online_tnr.N": np.full(rows, 200.0),
            "actions.mu": rng.uniform(20, 80, rows),
            "actions.sigma": rng.uniform(5, 40, rows),
            "actions.N": rng.integers(2, 200, rows).astype(float),
        }
    )
    h.loc[3, "actions.sigma"] = np.nan
    h.loc[4, "actions.N"] = 2.0
    h.loc[5, ["actions.mu", "actions.sigma", "actions.N"]] = (np.nan, np.nan, 0.0)
    return h


def test_the_nll_of_all_rows_at_once_is_the_nll_row_by_row():
    """``calibrate.nll_of_rows`` (arrays) equals ``calibrate.component_nll`` called on each row's
    scalars, missing spreads and empty samples included."""
    rng = np.random.default_rng(3)
    history = _history(rng)
    for c in st.observed(jaquier.SUBJECTS["s3"]):
        keys = ("events", "N") if isinstance(c, cb.Proportion) else ("mu", "sigma", "N")
        one_by_one = [
            cb.component_nll(c, {k: float(r[f"{c.name}.{k}"]) for k in keys}) for _, r in history.iterrows()
        ]
        assert all(isinstance(x, float) for x in one_by_one)
        np.testing.assert_allclose(cb.nll_of_rows((c,), history), one_by_one, rtol=1e-12)


def test_parametric_draw_has_the_seeds_sampling_laws():
    """Redrawn k ~ Binomial(n, k/n); means ~ Normal(mean, std^2 / n); (n - 1) std*^2 / std^2 ~
    chi-square(n - 1): checked by their moments over 4,000 draws."""
    obs = st.observed(jaquier.SUBJECTS["s2"])
    draw, rng = st.parametric_draw(obs), np.random.default_rng(0)
    draws = [draw(rng) for _ in range(4000)]
    k = np.array([d[0].k for d in draws])
    p = obs[0].k / obs[0].n
    assert abs(k.mean() - obs[0].k) < 4 * np.sqrt(obs[0].n * p * (1 - p) / len(k))
    assert k.var() == pytest.approx(obs[0].n * p * (1 - p), rel=0.1)
    a = obs[2]
    means = np.array([d[2].mean for d in draws])
    assert abs(means.mean() - a.mean) < 4 * a.std / np.sqrt(a.n * len(means))
    assert means.std() == pytest.approx(a.std / np.sqrt(a.n), rel=0.06)
    x = (a.n - 1) * np.array([d[2].std for d in draws]) ** 2 / a.std**2
    assert sps.kstest(x, sps.chi2(a.n - 1).cdf).pvalue > 1e-3


def test_fit_recovers_a_known_decoder(trial, tmp_path):
    """Seed statistics made by a direct call at a known decoder (d = 1.0 split evenly, confidence
    0.5), at the seed's sizes: accuracies as counts of 94 per label (s1's), the actions per reached
    target (their mean and std over 512 runs) as if from 4 targets. A fit of the study's size over tpr
    and confidence (tnr at the truth) lands near them, and the parametric bootstrap's 95% interval of
    each holds the truth. (With 5 x 6 candidates the confidence's interval stopped at 0.505: the
    bootstrap chooses among evaluated points only, so it cannot reach beyond where the search went.)"""
    rate, confidence = float(sps.norm.cdf(0.5)), 0.5
    _, out = trial(_user(rate, rate, confidence=confidence), seed=9)
    reached = out["n_actions"][out["success"].astype(bool)]
    obs = (
        cb.Proportion("online_tpr", "decoder_tpr", round(float(out["decoder_tpr"].mean()) * 94), 94),
        cb.Proportion("online_tnr", "decoder_tnr", round(float(out["decoder_tnr"].mean()) * 94), 94),
        cb.Sample("actions", "n_actions", float(reached.mean()), float(reached.std(ddof=1)), 4, "success"),
    )
    doc = DOC._replace(params=DOC.params._replace(user=_user(rate, rate)))
    raw = {
        "objective": "errp-table2",
        "trials": TRIALS,
        "chunk": 2 * TRIALS,
        "vary": {"user.tpr": st.BOUNDS["user.tpr"], "user.confidence": st.BOUNDS["user.confidence"]},
        "tune": {"method": "calibrate"},
    }
    spec = specs.parse(raw, "<recovery>", base=doc)
    cal = cb.fit(spec, obs, tmp_path, st.GENERATIONS, st.POPULATION, progress=False)
    assert abs(cal.best[0] - rate) < 0.06 and abs(np.log(cal.best[1] / confidence)) < np.log(2.0)
    boot = cb.bootstrap(cal, st.parametric_draw(obs), 100, 0)
    for path, truth in (("user.tpr", rate), ("user.confidence", confidence)):
        lo, hi = np.quantile(boot[path], [0.025, 0.975])
        assert lo <= truth <= hi, (path, lo, hi)


def test_study_tables_at_a_tiny_size(tmp_path, monkeypatch):
    """Two subjects, 2 x 4 candidates: every table has its rows, the values are in range, the seed's
    intervals are the t interval and Clopper-Pearson by hand, the visit maps peak at 1."""
    monkeypatch.setattr(st, "GENERATIONS", 2)
    monkeypatch.setattr(st, "POPULATION", 4)
    monkeypatch.setattr(st, "BOOTSTRAP", 20)
    monkeypatch.setattr(st, "PREDICTION_FACTOR", 2)
    subjects = {k: jaquier.SUBJECTS[k] for k in ("s1", "s4")}
    summary = st.run(TRIALS, 0, tmp_path, DOC, subjects=subjects)
    assert summary.startswith(f"{TRIALS} runs per candidate, 2 x 4 candidates")
    fit = pd.read_csv(tmp_path / "calibrated_fit.csv")
    assert len(fit) == 8 and set(fit.leaf) == {*st.BOUNDS, "d"}
    for leaf, b in st.BOUNDS.items():
        rows = fit[fit.leaf == leaf]
        assert rows.fitted.between(b["lo"], b["hi"]).all()
        assert (rows.bootstrap_lo <= rows.bootstrap_hi).all() and (rows.profile_lo <= rows.profile_hi).all()
    for _, rows in fit.groupby("subject"):
        v = rows.set_index("leaf").fitted
        assert v["d"] == pytest.approx(sps.norm.ppf(v["user.tpr"]) + sps.norm.ppf(v["user.tnr"]))
    act = pd.read_csv(tmp_path / "calibrated_actions.csv").set_index(["subject", "decoder"])
    assert len(act) == 6 and (act.loc[(slice(None), "default"), "runs"] == 2 * TRIALS).all()
    s1 = act.loc[("s1", "seed")]
    assert s1.actions_hi - 47 == pytest.approx(sps.t.ppf(0.975, 3) * 6 / 2)
    s4 = act.loc[("s4", "seed")]
    clopper_pearson = (sps.beta.ppf(0.025, 3, 2), sps.beta.ppf(0.975, 4, 1))
    assert (s4.success_lo, s4.success_hi) == pytest.approx(clopper_pearson)
    pred = pd.read_csv(tmp_path / "calibrated_predictions.csv")
    assert len(pred) == 2 * 2 * 5 + 2  # subjects x decoders x (2 accuracies, mean, std, reached), totals
    for model in ("default", "calibrated"):  # 7 of 8 reached or more: by hand from the two success rates
        p1, p4 = (act.loc[(name, model), "success"] for name in ("s1", "s4"))
        total = pred[(pred.subject == "all") & (pred.decoder == model)].iloc[0]
        assert total.seed == 7 and total.model == pytest.approx(4 * (p1 + p4))
        assert total.p_seed_or_more == pytest.approx(
            p1**4 * (p4**4 + 4 * p4**3 * (1 - p4)) + 4 * p1**3 * (1 - p1) * p4**4
        )
    pred = pred[pred.subject != "all"]
    reached = pred[pred.name == "reached"]
    assert (~reached.fitted).all() and pred[pred.name != "reached"].fitted.all()
    assert ((reached.lo >= 0) & (reached.hi <= 4) & (reached.lo <= reached.hi)).all()
    assert reached.p_seed_or_more.between(0, 1).all()
    acc = pd.read_csv(tmp_path / "calibrated_accuracies.csv")
    assert acc.measured_tpr.between(0.5, 1).all() and acc.correct_share.between(0.2, 0.8).all()
    visits = pd.read_csv(tmp_path / "calibrated_fig9_visits.csv")
    peaks = visits.groupby(["subject", "decoder"]).normalised.max()
    assert len(peaks) == 4 and (peaks == 1.0).all()
    runs = pd.read_csv(tmp_path / "calibrated_fig9_runs.csv")
    assert runs.target_normalised.between(0, 1).all() and runs.not_all_visited.between(0, 1).all()
    for stem in ("calibrated_table2", "calibrated_fig9"):
        assert (tmp_path / f"{stem}.png").stat().st_size > 0
