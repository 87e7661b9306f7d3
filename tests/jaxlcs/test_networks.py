"""The kind dispatch and the action/match read-out (jaxlcs.networks; SPEC 1.2, 2.6)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlcs import networks
from jaxlcs.config import XCSFConfig
from jaxlcs.population import random_networks
from tests.jaxlcs import reference

# SPEC 2.6's table, column by column: (out1 high, out2 high) -> code.
DECODING = {(True, True): 0, (True, False): 1, (False, True): 2, (False, False): 3}


def test_decode_and_match_follow_the_spec_tables():
    for out1, out2, dont_match in itertools.product([True, False], repeat=3):
        high = jnp.array([out1, out2, dont_match])
        assert int(networks.decode(high)) == DECODING[(out1, out2)]
        assert bool(networks.matches(high)) == (not dont_match)


def test_decode_keeps_leading_axes():
    high = jnp.array(list(itertools.product([True, False], repeat=3))).reshape(2, 4, 3)
    codes = np.asarray(networks.decode(high))
    assert codes.shape == (2, 4) and codes.dtype == np.int32
    for idx in np.ndindex(2, 4):
        h = np.asarray(high[idx])
        assert codes[idx] == DECODING[(bool(h[0]), bool(h[1]))]


@pytest.mark.parametrize("kind", ["snn", "mlp"])
def test_evaluate_dispatches_to_the_kernel(kind):
    # The draw of test_snn / test_mlp (same arguments, so its compilation is reused).
    n, h = 40, 6
    cfg = XCSFConfig(net=kind, max_hidden=h)
    draw = jax.jit(random_networks, static_argnums=(1, 2, 3, 4))
    net, _ = draw(jax.random.PRNGKey(0), n, cfg, 2, h)
    x = jnp.array([0.3, 0.6], jnp.float32)
    state = networks.initial_state(kind, n, 2, cfg)
    high, new = jax.jit(networks.evaluate, static_argnums=(0, 4))(kind, net, x, state, cfg)
    arr = jax.tree.map(np.asarray, net)
    lif = reference.LIF(cfg.snn_a, cfg.snn_b, cfg.snn_c, cfg.snn_mthresh)
    for k in range(n):
        if kind == "snn":
            r = reference.snn_rollout(
                arr.weights[k],
                arr.enabled[k],
                arr.node_alive[k],
                arr.node_sign[k],
                np.asarray(x),
                [cfg.snn_c_ini] * (2 + h + 3),
                [False] * h,
                lif,
                cfg.window,
            )
            assert r.margin > 1e-5
            expected = np.asarray(r.counts) >= cfg.high_spikes
            np.testing.assert_allclose(np.asarray(new.membrane[k]), r.membrane, atol=1e-5)
        else:
            out = reference.mlp_forward(
                arr.weights[k], arr.enabled[k], arr.bias[k], arr.node_alive[k], np.asarray(x)
            )
            assert min(abs(v - 0.5) for v in out) > 1e-6
            expected = np.asarray(out) > 0.5
        np.testing.assert_array_equal(np.asarray(high[k]), expected)
    if kind == "mlp":
        assert new is None


def test_mu_max_bounds_mu_at_birth_and_leaves_the_other_rates():
    """Newborn rates are U(0, rate_init_max] floored at rate_min (SPEC 2.8, 3.2); the mu_max
    ablation clamps mu alone, so the other three rates are those drawn without it."""
    draw = jax.jit(random_networks, static_argnums=(1, 2, 3))
    key = jax.random.PRNGKey(1)
    _, free = draw(key, 500, XCSFConfig(net="snn", max_hidden=4), 2)
    _, capped = draw(key, 500, XCSFConfig(net="snn", max_hidden=4, mu_max=0.25), 2)
    free, capped = np.asarray(free), np.asarray(capped)
    assert free[:, 0].max() > 0.9  # U(0, 1]: the cap binds
    np.testing.assert_array_equal(capped[:, 0], np.minimum(free[:, 0], np.float32(0.25)))
    np.testing.assert_array_equal(capped[:, 1:], free[:, 1:])


def test_birth_floor_is_rate_min_rounded_up_to_float32():
    """SPEC 3.2's floor at birth: with every draw below it, each newborn rate is rate_min rounded
    up to float32, never the nearest float32 (0.01's lies below 0.01), as in the GA's clamp."""
    config = XCSFConfig(net="mlp", max_hidden=2, rate_min=0.01, rate_init_max=(1e-3,) * 4)
    assert float(np.float32(0.01)) < 0.01
    _, rates = jax.jit(random_networks, static_argnums=(1, 2, 3))(
        jax.random.PRNGKey(0), 64, config, 2
    )
    rates = np.asarray(rates).astype(np.float64)
    assert np.all(rates >= 0.01)
    assert np.all(rates == float(np.nextafter(np.float32(0.01), np.float32(1.0))))


def test_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="kind"):
        networks.initial_state("rbf", 1, 2, XCSFConfig())
