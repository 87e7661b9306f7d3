"""Pattern tables (jaxlcs.patterns): a fresh-membrane spiking classifier's lookup equals its
evaluation, and uncertain inputs are flagged."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlcs import networks, patterns, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import empty, random_networks

CFG = XCSFConfig(net="snn", N=64, max_hidden=4, initial_hidden=3)


def _trains_by_hand(x: float, window: int = 5) -> tuple[int, float]:
    """The input neuron of SPEC 2.4 at the paper's constants, in plain python floats."""
    m, code, margin = 0.5, 0, float("inf")
    for k in range(window):
        m = max(0.0, m + x + 0.3 - 0.05 * m)
        margin = min(margin, abs(m - 1.0))
        if m > 1.0:
            code |= 1 << k
            m = 0.0
    return code, margin


def test_paper_constants_give_five_trains_with_representatives_of_their_own_train():
    ps = patterns.for_config(CFG, 2)
    assert ps.n_codes == 5 and ps.n_patterns == 25
    for code, rep in zip(ps.codes, ps.reps, strict=True):
        got, margin = _trains_by_hand(rep)
        assert got == code and margin > patterns.MARGIN


@pytest.mark.parametrize("x", [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0])
def test_device_trains_match_the_hand_computed_ones(x):
    code, margin = patterns.trains(jnp.float32(x), 0.3, 0.05, 0.0, 0.5, 1.0, 5, xp=jnp)
    want_code, want_margin = _trains_by_hand(x)
    assert int(code) == want_code
    assert float(margin) == pytest.approx(want_margin, abs=1e-5)


def test_tables_apply_only_to_fresh_membrane_spiking_nets():
    assert patterns.for_config(XCSFConfig(net="mlp"), 2) is None
    assert patterns.for_config(XCSFConfig(net="snn", tcs=True), 2) is None
    assert patterns.for_config(XCSFConfig(net="snn", snn_input="current"), 2) is None
    assert patterns.for_config(XCSFConfig(net="snn", eval_cache=False), 2) is None
    assert patterns.for_config(XCSFConfig(net="snn"), 8) is None  # 5^8 > MAX_PATTERNS
    assert empty(XCSFConfig(net="snn", tcs=True, N=10), 2, 4).cache is None
    assert empty(XCSFConfig(net="snn", N=10), 2, 4).cache["table"].shape == (14, 25)
    assert empty(XCSFConfig(net="snn", N=10, eval_cache=False), 2, 4).cache is None


def test_bad_pattern_tables_value_raises():
    with pytest.raises(ValueError, match="eval_cache"):
        XCSFConfig(eval_cache="yes")


@pytest.mark.parametrize("kernel", ["native", "xla"])
def test_lookup_equals_evaluation_of_every_network(kernel):
    """Random networks with grown hidden layers, on random inputs: the table's high bits are
    the evaluation's wherever the pattern is certain, and the lookup path falls back to it."""
    cfg = XCSFConfig(net="snn", N=300, max_hidden=4, initial_hidden=3, snn_kernel=kernel)
    net, _ = random_networks(jax.random.PRNGKey(3), 300, cfg, 2)
    pop = empty(cfg, 2, 4)
    pop = pop.replace(net=jax.tree.map(lambda a, v: a.at[:300].set(v), pop.net, net))
    pop = pop.replace(alive=pop.alive.at[:300].set(True))
    assert pop.cache is None  # replacing the networks dropped the tables
    pop = xcsf.with_cache(pop, cfg, 2)
    ps = patterns.for_config(cfg, 2)
    xs = jax.random.uniform(jax.random.PRNGKey(4), (60, 2))
    # Inputs right at a train boundary are uncertain and take the evaluation.
    xs = jnp.concatenate([xs, jnp.asarray([[0.0, 1.0], [1.0, 1.0]], jnp.float32)])
    fresh = networks.initial_state("snn", pop.capacity, 2, cfg)
    lookup = jax.jit(lambda p, x: xcsf.population_high(p, x, cfg))
    n_distinct = set()
    for x in xs:
        want, _ = networks.evaluate("snn", pop.net, x, fresh, cfg)
        p, certain = patterns.pattern_of(ps, x)
        if bool(certain):
            n_distinct.add(int(p))
            table_high = patterns.decode(pop.cache["table"][:, int(p)])
            np.testing.assert_array_equal(np.asarray(table_high), np.asarray(want))
        np.testing.assert_array_equal(np.asarray(lookup(pop, x)), np.asarray(want))
    assert len(n_distinct) >= 10  # the inputs exercised many patterns


def test_uncertain_input_is_flagged():
    ps = patterns.for_config(CFG, 2)
    # Find an input whose membrane passes within MARGIN of the threshold (a train boundary).
    xs = np.linspace(0.0, 1.0, 200001, dtype=np.float32)
    _, margin = patterns.trains(xs.astype(np.float64), 0.3, 0.05, 0.0, 0.5, 1.0, 5)
    edge = xs[np.argmin(margin)]
    _, certain = patterns.pattern_of(ps, jnp.asarray([edge, 0.5], jnp.float32))
    assert not bool(certain)
    _, certain = patterns.pattern_of(ps, jnp.asarray([ps.reps[0], ps.reps[1]], jnp.float32))
    assert bool(certain)
