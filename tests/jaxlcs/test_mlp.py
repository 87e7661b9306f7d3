"""Sigmoid MLP kernels (jaxlcs.mlp) against the plain-python reference and a hand-computed net."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxlcs import mlp
from jaxlcs.config import XCSFConfig
from jaxlcs.population import N_OUTPUTS, Networks, live_links, random_networks
from tests.jaxlcs import reference

N_IN = 2
H = 6
C = 40
CONFIG = XCSFConfig(net="mlp", max_hidden=H)
# An output this close to 0.5 may read high or low between float32 and float64.
MARGIN = 1e-6

outputs = jax.jit(mlp.outputs)
evaluate = jax.jit(mlp.evaluate)


random_networks_jit = jax.jit(random_networks, static_argnums=(1, 2, 3, 4))


def draw_networks(seed: int, n: int = C, p_link: float = 0.8, dirty: bool = False) -> Networks:
    """Random MLPs: `random_networks` with every hidden neuron alive and every legal link enabled
    (U[-1,1] weights and biases), then in numpy: a random subset of the hidden neurons kept alive
    (0 to H of them, not a prefix) and each of their links kept with p_link. `dirty` leaves the
    weights of disabled links and the links and biases of dead neurons, which the kernels must
    ignore."""
    net = jax.tree.map(
        np.asarray, random_networks_jit(jax.random.PRNGKey(seed), n, CONFIG, N_IN, H)[0]
    )
    rng = np.random.default_rng(seed)
    n_alive = rng.integers(0, H + 1, n)
    alive = rng.random((n, H)).argsort(axis=1) < n_alive[:, None]
    live = live_links(net.enabled, alive, N_IN)
    enabled = live & (rng.random(live.shape) < p_link)
    weights, bias = net.weights, net.bias.copy()
    if dirty:
        enabled = enabled | (net.enabled & (rng.random(live.shape) < 0.3))
    else:
        weights = np.where(enabled, weights, 0.0)
        bias[:, :H] = np.where(alive, bias[:, :H], 0.0)
    return Networks(
        weights=jnp.asarray(weights, jnp.float32),
        enabled=jnp.asarray(enabled),
        bias=jnp.asarray(bias, jnp.float32),
        node_alive=jnp.asarray(alive),
        node_sign=jnp.asarray(net.node_sign),
    )


def reference_outputs(net: Networks, x) -> np.ndarray:
    net = jax.tree.map(np.asarray, net)
    return np.array(
        [
            reference.mlp_forward(
                net.weights[k], net.enabled[k], net.bias[k], net.node_alive[k], np.asarray(x)
            )
            for k in range(net.weights.shape[0])
        ]
    )


def assert_matches_reference(net: Networks, x) -> None:
    ref = reference_outputs(net, x)
    np.testing.assert_allclose(np.asarray(outputs(net, x)), ref, atol=1e-5)
    clear = np.abs(ref - 0.5) > MARGIN
    np.testing.assert_array_equal(np.asarray(evaluate(net, x))[clear], (ref > 0.5)[clear])


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    x=st.tuples(st.floats(0, 1, width=32), st.floats(0, 1, width=32)),
    p_link=st.sampled_from([0.3, 0.8, 1.0]),
)
def test_population_matches_reference(seed, x, p_link):
    assert_matches_reference(draw_networks(seed, p_link=p_link), jnp.asarray(x, jnp.float32))


def test_dead_neurons_and_disabled_links_are_ignored():
    assert_matches_reference(draw_networks(5, dirty=True), jnp.array([0.3, 0.9], jnp.float32))


def test_one_net_by_hand():
    # One live hidden neuron h with links x1 -> h (1.0), x2 -> h (-1.0), bias 0; outputs
    # o_k = sigmoid(w_k * h + b_k). With x = (0.5, 0.5): h = sigmoid(0) = 0.5, so
    #   o1: w = 2, b = -1   -> sigmoid(0)    = 0.5      -> low (high needs > 0.5)
    #   o2: w = 4, b = 0    -> sigmoid(2)    = 0.880797 -> high
    #   o3: w = 0, b = -0.5 -> sigmoid(-0.5) = 0.377541 -> low
    w = np.zeros((H + N_OUTPUTS, N_IN + H), np.float32)
    w[0, 0], w[0, 1] = 1.0, -1.0
    w[H:, N_IN] = [2.0, 4.0, 0.0]
    bias = np.zeros(H + N_OUTPUTS, np.float32)
    bias[H:] = [-1.0, 0.0, -0.5]
    alive = np.zeros(H, bool)
    alive[0] = True
    net = Networks(
        weights=jnp.asarray(w),
        enabled=jnp.asarray(w != 0),
        bias=jnp.asarray(bias),
        node_alive=jnp.asarray(alive),
        node_sign=jnp.ones(H, jnp.float32),
    )
    out = mlp.forward(net, jnp.array([0.5, 0.5], jnp.float32))
    np.testing.assert_allclose(np.asarray(out), [0.5, 0.880797, 0.377541], atol=1e-6)
    batch = jax.tree.map(lambda a: a[None], net)
    np.testing.assert_array_equal(
        np.asarray(mlp.evaluate(batch, jnp.array([0.5, 0.5]))), [[0, 1, 0]]
    )


def test_vmap_over_seeds_equals_each_seed_alone():
    nets = [draw_networks(30 + s) for s in range(3)]
    xs = jnp.asarray(np.random.default_rng(1).random((3, N_IN)), jnp.float32)
    stack = partial(jax.tree.map, lambda *a: jnp.stack(a))
    batched = jax.jit(jax.vmap(mlp.outputs))(stack(*nets), xs)
    for s in range(3):
        np.testing.assert_array_equal(np.asarray(batched[s]), np.asarray(outputs(nets[s], xs[s])))


def test_new_values_do_not_recompile():
    def run(net, x):
        return mlp.evaluate(net, x)

    f = jax.jit(run)  # a fresh function: its own compilation cache
    f(draw_networks(40), jnp.array([0.1, 0.2]))
    f(draw_networks(41), jnp.array([0.8, 0.3]))
    assert f._cache_size() == 1
