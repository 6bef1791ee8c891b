"""The per-sample filter loop equals the scanned filter, never retraces, and rejects bad recordings."""

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from bcijax.commands import Command
from bcijax.errors import InvalidParameter, InvalidProbability
from bcijax.filters import cascade_filter, cascade_params, run
from bcijax.hardware.replay import COLUMNS, FilterLoop, load_probabilities, main, replay


def recording(n=80, seed=12):
    return np.random.default_rng(seed).dirichlet([2, 0.5, 0.5, 0.5], size=n)


def test_loop_matches_scan_and_compiles_once():
    probs = recording()
    params = cascade_params()
    loop = FilterLoop(cascade_filter, params)
    assert loop.compilations() == 1  # compiled when built: the first sample does not wait for it
    pushed = [loop.push(x) for x in probs]
    _, expected = run(cascade_filter, params, jnp.asarray(probs, jnp.float32))
    np.testing.assert_array_equal([o.command for o in pushed], expected.command)
    np.testing.assert_allclose([o.y_sense for o in pushed], expected.y_sense, atol=1e-6)
    assert loop.compilations() == 1
    bad = loop.push(np.array([np.nan, 0.5, 0.25, 0.25]))
    assert bool(bad.invalid) and int(bad.command) == -1 and loop.compilations() == 1


def test_recording_validation_and_cli(tmp_path):
    good = tmp_path / "good.csv"
    pd.DataFrame(recording(), columns=COLUMNS).to_csv(good, index=False)
    probs = load_probabilities(good)
    assert probs.shape == (80, 4)
    out = tmp_path / "commands.csv"
    assert main([str(good), "--out", str(out)]) == 0
    table = pd.read_csv(out)
    assert len(table) == 80 and set(table["command"]) <= {"NONE", "LEFT", "RIGHT", "FORWARD", "BACKWARD"}

    bad = tmp_path / "bad.csv"
    rows = recording(5)
    rows[3] = [0.5, 0.5, 0.5, 0.5]
    pd.DataFrame(rows, columns=COLUMNS).to_csv(bad, index=False)
    with pytest.raises(InvalidProbability, match="sum to 1"):
        load_probabilities(bad)
    wrong = tmp_path / "wrong.csv"
    pd.DataFrame(rows, columns=["a", "b", "c", "d"]).to_csv(wrong, index=False)
    with pytest.raises(InvalidParameter, match="p_left"):
        load_probabilities(wrong)


class FakeClock:
    """A clock that advances only when told: a push costs ``costs[k]`` seconds, a sleep its argument."""

    def __init__(self, costs):
        self.now, self.costs, self.sleeps = 10.0, list(costs), []

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.sleeps.append(seconds)
        self.now += seconds


class CostlyLoop:
    """Wraps a FilterLoop; each push advances the fake clock by its cost."""

    def __init__(self, loop, clock):
        self.loop, self.clock, self.k = loop, clock, 0

    def push(self, x):
        self.clock.now += self.clock.costs[self.k]
        self.k += 1
        return self.loop.push(x)


def test_realtime_pacing_follows_the_schedule():
    """Sample k is pushed at t0 + k / rate: with pushes of 4 ms at 80 Hz each sleep is 12.5 - 4 = 8.5 ms;
    a 30 ms push puts the loop 17.5 ms late: no sleep until it has caught up, after push 5 at
    t0 + 67 ms, which sleeps to the tick at t0 + 75 ms."""
    costs = [0.004, 0.004, 0.030, 0.004, 0.004, 0.004]
    clock = FakeClock(costs)
    loop = CostlyLoop(FilterLoop(cascade_filter, cascade_params()), clock)
    table = replay(recording(len(costs)), loop, rate_hz=80.0, clock=clock, sleep=clock.sleep)
    assert len(table) == len(costs)
    expected = [0.0085, 0.0085, 0.0, 0.0, 0.0, 0.008]  # by hand: tick k+1 = t0 + 0.0125 (k+1)
    np.testing.assert_allclose(clock.sleeps, expected, atol=1e-12)
    assert clock.now - 10.0 == pytest.approx(len(costs) / 80.0, abs=1e-12)  # no accumulated delay


def test_wrong_sample_length_refused_without_retrace(tmp_path):
    loop = FilterLoop(cascade_filter, cascade_params())
    loop.push(recording(1)[0])
    for n in (3, 5):
        with pytest.raises(
            InvalidProbability,
            match=rf"x='shape \({n},\)' breaks the rule: each sample must have shape \(4,\)",
        ):
            loop.push(np.full(n, 1 / n))
    assert loop.compilations() == 1
    five = tmp_path / "five.csv"
    rows = np.random.default_rng(1).dirichlet(np.ones(5), size=4)
    pd.DataFrame(rows, columns=[*COLUMNS, "p_rest"]).to_csv(five, index=False)
    with pytest.raises(InvalidProbability, match="exactly the probability columns"):
        load_probabilities(five)


def test_replay_loads_a_parameter_file(tmp_path, capsys):
    """A tuned filters file (lower thresholds) drives the replay: its commands are the cascade's with
    the file's parameters, and differ from the defaults'; a file without the filter is refused."""
    from bcijax import documents, paramfile

    mapping = documents.to_mapping(documents.defaults("filters"))
    for name in ("direction", "sense"):
        documents.replace_leaf(mapping, f"cascade.{name}.command_threshold", 0.1)
    doc = documents.from_mapping(mapping)
    path = documents.save(doc, tmp_path / "tuned.toml")
    rng = np.random.default_rng(4)
    probs = rng.dirichlet(np.ones(4), 200)
    csv = tmp_path / "rec.csv"
    pd.DataFrame(probs, columns=COLUMNS).to_csv(csv, index=False)
    out = tmp_path / "commands.csv"
    assert main([str(csv), "--params", str(path), "--out", str(out)]) == 0
    got = pd.read_csv(out)["command"].to_numpy()
    _, expected = run(cascade_filter, doc.params.cascade, jnp.asarray(probs, jnp.float32))
    names = ["NONE" if c < 0 else Command(int(c)).name for c in np.asarray(expected.command)]
    np.testing.assert_array_equal(got, names)
    assert main([str(csv), "--out", str(tmp_path / "default.csv")]) == 0
    assert not np.array_equal(got, pd.read_csv(tmp_path / "default.csv")["command"].to_numpy())
    errp = documents.save(documents.defaults("errp"), tmp_path / "errp.toml")
    with pytest.raises(paramfile.ParamFileError, match="has no 'cascade' filter"):
        main([str(csv), "--params", str(errp)])
