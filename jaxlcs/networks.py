"""One entry point for both network kinds, and the action/match read-out (SPEC 1.2, 2.6).

Device side, except that `kind` and `config` are static python values (a jitted caller closes over
them or marks them static).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlcs import mlp, snn
from jaxlcs.config import XCSFConfig
from jaxlcs.population import DONT_MATCH, Networks

OUT1, OUT2 = 0, 1


def initial_state(
    kind: str, n_classifiers: int, n_inputs: int, config: XCSFConfig
) -> snn.SNNState | None:
    """Fresh evaluation state of C classifiers: membranes at c_ini for the SNN, none for the MLP."""
    if kind == "snn":
        return snn.initial_state(n_classifiers, n_inputs, config.max_hidden, config.snn_c_ini)
    if kind == "mlp":
        return None
    raise ValueError(f"kind must be 'snn' or 'mlp', got {kind!r}")


def evaluate(
    kind: str, net: Networks, x: jax.Array, state: snn.SNNState | None, config: XCSFConfig
) -> tuple[jax.Array, snn.SNNState | None]:
    """High bits [C, O] bool of every classifier on input x [I], and the new state.

    The MLP is stateless and hands `state` back unchanged; the SNN runs one `window` rollout from
    `state` (SPEC 2.7: the caller resets it or carries it).
    """
    if kind == "snn":
        high, _, state = snn.evaluate(net, x, state, snn.SNNParams.from_config(config))
        return high, state
    if kind == "mlp":
        return mlp.evaluate(net, x), state
    raise ValueError(f"kind must be 'snn' or 'mlp', got {kind!r}")


def decode(high: jax.Array) -> jax.Array:
    """Action code [...] int32 from high bits [..., O]: (H,H) -> 0, (H,L) -> 1, (L,H) -> 2,
    (L,L) -> 3, the column order of SPEC 2.6's decoding table."""
    low1 = (~high[..., OUT1]).astype(jnp.int32)
    low2 = (~high[..., OUT2]).astype(jnp.int32)
    return 2 * low1 + low2


def matches(high: jax.Array) -> jax.Array:
    """Match flags [...] bool from high bits [..., O]: the don't-match neuron is low (SPEC 1.2)."""
    return ~high[..., DONT_MATCH]
