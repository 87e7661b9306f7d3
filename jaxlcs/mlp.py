"""Feed-forward sigmoid classifier networks (paper Sect. 4 "MLP Classifiers"; SPEC 2.2).

Device side: every function here is pure and jittable.

A network follows the padded layout of `jaxlcs.population.Networks` (links ``[target, source]``,
targets = H hidden then O outputs, sources = I inputs then H hidden). Only input->hidden and
hidden->output links take part, as the MLP has no recurrent or intra-layer links; hidden and
output units have biases (SPEC 2.2 [A]); a dead hidden neuron contributes nothing. An output is
high if it is > 0.5.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlcs.population import Networks

HIGH = 0.5  # an output above this is high, at or below it low (paper Sect. 4)


def forward(net: Networks, x: jax.Array) -> jax.Array:
    """Output activations [O] of one classifier (Networks without a leading axis) on input x [I]."""
    n_hidden = net.node_alive.shape[-1]
    n_in = x.shape[-1]
    w = jnp.where(net.enabled, net.weights, 0.0)
    hidden = jax.nn.sigmoid(w[:n_hidden, :n_in] @ x + net.bias[:n_hidden])
    # Dead neurons would otherwise send sigmoid(0) = 0.5 down any link left enabled.
    hidden = jnp.where(net.node_alive, hidden, 0.0)
    return jax.nn.sigmoid(w[n_hidden:, n_in:] @ hidden + net.bias[n_hidden:])


def outputs(net: Networks, x: jax.Array) -> jax.Array:
    """Output activations [C, O] of every classifier (Networks with leading axis C) on x [I]."""
    return jax.vmap(forward, in_axes=(0, None))(net, x)


def evaluate(net: Networks, x: jax.Array) -> jax.Array:
    """High bits [C, O] bool of every classifier (Networks with leading axis C) on x [I]."""
    return outputs(net, x) > HIGH


def cached_weights(net: Networks) -> dict[str, jax.Array]:
    """The evaluation cache of classifiers (Networks with leading axis R): the enabled
    input->hidden weights "w_hid" [R, H, I] and hidden->output weights "w_out" [R, O, H], the
    slices `forward` takes (`jaxlcs.population.Population.cache`)."""
    n_hidden = net.node_alive.shape[-1]
    n_in = net.weights.shape[-1] - n_hidden
    w = jnp.where(net.enabled, net.weights, 0.0)
    return {"w_hid": w[:, :n_hidden, :n_in], "w_out": w[:, n_hidden:, n_in:]}


def _forward_cached(w_hid, w_out, bias, node_alive, x):
    """`forward` of one classifier from its cached weights: the same operations."""
    n_hidden = node_alive.shape[-1]
    hidden = jax.nn.sigmoid(w_hid @ x + bias[:n_hidden])
    hidden = jnp.where(node_alive, hidden, 0.0)
    return jax.nn.sigmoid(w_out @ hidden + bias[n_hidden:])


def evaluate_cached(cache: dict[str, jax.Array], net: Networks, x: jax.Array) -> jax.Array:
    """`evaluate` from the cached weights (`cached_weights`) and the networks' biases and live
    neurons, which reads a fifth of the memory: high bits [C, O] bool on x [I]."""
    out = jax.vmap(_forward_cached, in_axes=(0, 0, 0, 0, None))(
        cache["w_hid"], cache["w_out"], net.bias, net.node_alive, x
    )
    return out > HIGH
