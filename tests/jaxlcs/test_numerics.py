"""Batch-shape-independent arithmetic (jaxlcs.numerics) against plain float64 values and against
the same rows computed alone."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlcs.numerics import decay, float32_at_least, float32_at_most, tree_sum


def _alone_and_batched(f, rows: np.ndarray, sizes) -> dict[int, int]:
    """For each batch size S: how many rows of vmap(f) over S rows differ from f on each alone."""
    g = jax.jit(jax.vmap(f))
    alone = np.stack([np.asarray(g(rows[i : i + 1]))[0] for i in range(len(rows))])
    return {s: int(np.sum(np.asarray(g(rows[:s])) != alone[:s])) for s in sizes if s <= len(rows)}


def test_tree_sum_is_the_same_in_any_batch():
    rows = np.random.default_rng(0).normal(size=(17, 1104)).astype(np.float32) * 100
    sizes = (2, 3, 4, 5, 6, 8, 16, 17)
    assert all(v == 0 for v in _alone_and_batched(tree_sum, rows, sizes).values())
    exact = rows.astype(np.float64).sum(axis=1)
    np.testing.assert_allclose(np.asarray(jax.vmap(tree_sum)(rows)), exact, rtol=0, atol=2e-3)


def test_tree_sum_axes_and_sizes():
    assert float(tree_sum(jnp.ones(1))) == 1.0
    assert float(tree_sum(jnp.arange(5.0))) == 10.0  # padded from 5 to 8
    np.testing.assert_array_equal(np.asarray(tree_sum(jnp.ones((3, 4)), axis=0)), [3.0] * 4)
    x = np.arange(24.0, dtype=np.float32).reshape(2, 3, 4)
    np.testing.assert_array_equal(np.asarray(tree_sum(jnp.asarray(x), axis=1)), x.sum(axis=1))


@pytest.mark.parametrize("rate", [0.0, 0.005, 0.45, 2.0])
def test_decay_follows_exp(rate):
    t = np.arange(0, 5000)
    got = np.asarray(jax.jit(lambda v: decay(rate, v))(t), np.float64)
    want = np.exp(-rate * t.astype(np.float64))
    normal = want > 1e-30
    np.testing.assert_allclose(got[normal], want[normal], rtol=1e-6)
    assert np.all(np.abs(got[~normal]) < 1e-30)
    assert float(decay(rate, 0)) == 1.0
    assert float(decay(rate, 1)) == np.float32(math.exp(-rate))


def test_decay_is_the_same_in_any_batch_and_checks_its_rate():
    t = np.arange(256, dtype=np.int32)
    counts = _alone_and_batched(lambda v: decay(0.005, v), t, (2, 3, 5, 6, 7, 16))
    assert all(v == 0 for v in counts.values())
    with pytest.raises(ValueError, match="rate"):
        decay(-0.1, 3)


@pytest.mark.parametrize("x", [0.01, 0.1, 0.0005, 1e-6, 0.3, 0.25, 1.0, 2.0**-40])
def test_float32_rounding_up_and_down_brackets_x_by_adjacent_float32_values(x):
    up, down = float32_at_least(x), float32_at_most(x)
    assert float(np.float32(up)) == up and float(np.float32(down)) == down  # both float32
    assert down <= x <= up
    if float(np.float32(x)) == x:  # exact in float32: both are x
        assert up == down == x
    else:  # adjacent: no float32 lies strictly between them
        assert float(np.nextafter(np.float32(down), np.float32(np.inf))) == up
