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
