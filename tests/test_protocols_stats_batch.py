"""Protocols, confidence intervals and the chunked batch runner."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bcijax.batch import map_chunked
from bcijax.commands import Command
from bcijax.errors import InvalidParameter
from bcijax.protocols import GILLINI_SEQUENCE, count_segments, intentions_from_segments
from bcijax.stats import mean_ci, proportion_ci


def test_gillini_sequence_expands_to_40_s_at_16_hz():
    intentions = intentions_from_segments(GILLINI_SEQUENCE)
    assert intentions.shape == (640,) and intentions.dtype == np.int32
    assert [int(intentions[i * 160]) for i in range(4)] == [
        Command.LEFT,
        Command.FORWARD,
        Command.RIGHT,
        Command.BACKWARD,
    ]
    assert count_segments(intentions) == 4


@pytest.mark.parametrize(
    "segments,name",
    [([(5, 1.0)], "segments[0].intention"), ([(0, 0.03)], "segments[0].duration_s"), ([], "segments")],
)
def test_protocol_validation(segments, name):
    with pytest.raises(InvalidParameter) as err:
        intentions_from_segments(segments)
    assert err.value.name == name


def test_mean_ci_hand_values():
    s = mean_ci(np.array([1.0, 2.0, 3.0, 4.0, np.nan]))
    assert s.n == 4 and s.mean == 2.5
    assert s.std == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    assert s.hi - s.mean == pytest.approx(1.959964 * s.std / 2, rel=1e-6)
    assert np.isnan(mean_ci(np.array([np.nan])).mean)


def test_wilson_interval_known_values():
    zero = proportion_ci(0, 10)
    assert zero.lo == pytest.approx(0.0, abs=1e-12) and zero.hi == pytest.approx(0.2775, abs=1e-4)
    half = proportion_ci(50, 100)
    assert half.lo == pytest.approx(0.4038, abs=1e-4) and half.hi == pytest.approx(0.5962, abs=1e-4)
    with pytest.raises(InvalidParameter):
        proportion_ci(11, 10)


def test_map_chunked_equals_direct_and_compiles_once():
    traces = []

    def fn(scale, x, y):
        traces.append(1)
        return {"sum": scale * jnp.sum(x) + y, "x": x}

    x = np.arange(30.0).reshape(10, 3)
    y = np.arange(10.0)
    out = map_chunked(fn, x, y, shared=(jnp.asarray(2.0),), chunk_size=4)
    np.testing.assert_allclose(out["sum"], 2 * x.sum(axis=1) + y)
    np.testing.assert_allclose(out["x"], x)
    map_chunked(fn, x, y, shared=(jnp.asarray(3.0),), chunk_size=4)  # new shared value: same executable
    assert len(traces) == 1


def test_map_chunked_sub_batches_equal_one_vmap():
    def fn(scale, x):  # a while_loop whose length depends on the element, as in the ErrP episodes
        return jax.lax.while_loop(lambda c: c[0] < x, lambda c: (c[0] + 1, c[1] + scale), (0.0, 0.0))[1]

    x = np.array([3.0, 0.0, 7.0, 1.0, 2.0, 5.0, 4.0])
    plain = map_chunked(fn, x, shared=(jnp.asarray(2.0),), chunk_size=7)
    for sub in (2, 3, 7):  # 7 elements in sub-batches of 2 or 3: padded up to 8 or 9
        out = map_chunked(fn, x, shared=(jnp.asarray(2.0),), chunk_size=7, sub_batch=sub)
        np.testing.assert_allclose(out, plain)
    np.testing.assert_allclose(plain, 2.0 * x)
    with pytest.raises(InvalidParameter, match="sub_batch"):
        map_chunked(fn, x, shared=(jnp.asarray(2.0),), sub_batch=0)


def test_map_chunked_validation():
    with pytest.raises(InvalidParameter, match="leading batch axis"):
        map_chunked(lambda a, b: a + b, np.zeros(3), np.zeros(4))
    with pytest.raises(InvalidParameter, match="chunk_size"):
        map_chunked(lambda a: a, np.zeros(3), chunk_size=0)
    keys = jax.random.split(jax.random.key(0), 5)
    out = map_chunked(lambda k: jax.random.uniform(k), keys, chunk_size=2)
    np.testing.assert_allclose(out, jax.vmap(jax.random.uniform)(keys))
