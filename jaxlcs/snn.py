"""Leaky integrate-and-fire classifier networks (paper Sect. 4 "SNN Classifiers", eqs. 2-3;
SPEC 2.3-2.5, 2.7). Device side: every function here is pure and jittable.

A network follows the padded layout of `jaxlcs.population.Networks` (links ``[target, source]``,
targets = H hidden then O outputs, sources = I inputs then H hidden). One *sub-step* updates, in
order, the input neurons (current = the scaled input value), the hidden neurons (current = spikes of
this sub-step's inputs plus spikes of the previous sub-step's hidden neurons, self-loops included)
and the outputs (current = this sub-step's hidden spikes). A hidden neuron's sign applies to its
outgoing spikes; inputs and outputs are excitatory; dead hidden neurons never spike and their
membranes stay as they are. An evaluation presents the same input for `window` sub-steps and calls
an output high if it spiked at least `high_spikes` times (SPEC 2.5).

The state carried between evaluations (TCS keeps it within a trial, non-TCS starts each evaluation
from `initial_state`; SPEC 2.7) is every membrane potential plus the hidden spikes of the last
sub-step, which the first sub-step of the next evaluation receives through the recurrent links.

Two implementations of the same dynamics:

- `step` / `rollout`: one classifier, in the cell style of spyx (``(x, state) -> (spikes, state)``,
  time in `lax.scan`). Clear, and what `vmap` gives for a handful of classifiers.
- `evaluate`: the population kernel, equal to ``vmap(rollout)`` but several times faster on CPU.
  XLA turns a vmapped per-classifier matvec into one small matrix product per classifier, and
  duplicates a sub-step's hidden currents into each of their consumers. The kernel therefore walks
  the population in blocks of `chunk` classifiers, moves each block to a classifier-last layout
  (``[target, source, B]``: every multiply-add is a vector op over B classifiers) that stays in
  cache for all sub-steps, and applies the hidden signs to the spikes rather than to the weights.
  Inside a block each layer's membranes and spikes travel as one "packed" array, the membrane
  where the neuron did not spike and -1 where it did (membranes are never negative, eq. 2), and
  every packed array is a loop carry, so each layer's currents are computed once per sub-step.
  `experiments/bench_kernels.py` measures the alternatives.
"""

from __future__ import annotations

import functools
import operator

import jax
import jax.numpy as jnp
from flax import struct

from jaxlcs.config import XCSFConfig
from jaxlcs.population import N_OUTPUTS, Networks

# Classifiers per block of `evaluate`: a block of weights (32 x 19 x 18 float32 = 44 KiB at
# H = 16) fits the 48 KiB L1 of the machine it was tuned on; 16-128 measured alike, 256+ slower
# (experiments/bench_kernels.py).
DEFAULT_CHUNK = 32
_SPIKED = -1.0  # packed value of a neuron that spiked this sub-step


@struct.dataclass
class SNNParams:
    """LIF constants (SPEC 2.4-2.5). Floats are traced leaves, so new values do not recompile;
    `window` and `high_spikes` set the rollout's length and are static."""

    a: jax.Array
    b: jax.Array
    c: jax.Array
    c_ini: jax.Array
    mthresh: jax.Array
    window: int = struct.field(pytree_node=False, default=5)
    high_spikes: int = struct.field(pytree_node=False, default=3)

    @classmethod
    def from_config(cls, config: XCSFConfig) -> SNNParams:
        """The paper's constants (or a variant) from a validated config, as float32 scalars."""

        def f32(v: float) -> jax.Array:
            return jnp.asarray(v, jnp.float32)

        return cls(
            a=f32(config.snn_a),
            b=f32(config.snn_b),
            c=f32(config.snn_c),
            c_ini=f32(config.snn_c_ini),
            mthresh=f32(config.snn_mthresh),
            window=config.window,
            high_spikes=config.high_spikes,
        )


@struct.dataclass
class SNNState:
    """Membranes and last hidden spikes. Shapes for C classifiers (no leading axis for one):

    membrane:      [C, I+H+O] float32, inputs then hidden then outputs, always >= 0
    hidden_spikes: [C, H] bool, hidden spikes of the last sub-step (act through recurrent links);
                   a neuron that spiked has membrane c (eq. 3), which `evaluate` relies on
    """

    membrane: jax.Array
    hidden_spikes: jax.Array


def initial_state(
    n_classifiers: int, n_inputs: int, max_hidden: int, c_ini: float | jax.Array
) -> SNNState:
    """Fresh state: every membrane at c_ini, no spikes (SPEC 2.7; paper Sect. 4 bootstrapping)."""
    n = n_inputs + max_hidden + N_OUTPUTS
    return SNNState(
        membrane=jnp.full((n_classifiers, n), c_ini, jnp.float32),
        hidden_spikes=jnp.zeros((n_classifiers, max_hidden), bool),
    )


def effective_weights(net: Networks) -> jax.Array:
    """Signed weights of the enabled links: [..., H+O, I+H] (weight * enabled * sign of the source).

    Inputs are excitatory; a hidden neuron's sign applies to its outgoing links (SPEC 2.3)."""
    sign = net.node_sign
    n_in = net.weights.shape[-1] - sign.shape[-1]
    source_sign = jnp.concatenate([jnp.ones(sign.shape[:-1] + (n_in,), sign.dtype), sign], axis=-1)
    return jnp.where(net.enabled, net.weights, 0.0) * source_sign[..., None, :]


def lif(m: jax.Array, current: jax.Array, params: SNNParams) -> tuple[jax.Array, jax.Array]:
    """The neuron model: one LIF update of membranes `m` [...] under `current` [...].

    Returns (spiked [...] bool, new membranes [...])."""
    # eq. 2 (LIF), clamped at 0 because "m is always > 0" (paper Sect. 4)
    m = jnp.maximum(0.0, m + current + params.a - params.b * m)
    spiked = m > params.mthresh
    return spiked, jnp.where(spiked, params.c, m)  # eq. 3 (reset to c)


def step(
    w_eff: jax.Array, alive: jax.Array, x: jax.Array, state: SNNState, params: SNNParams
) -> tuple[jax.Array, SNNState]:
    """One sub-step of one classifier (spyx cell style).

    w_eff: [H+O, I+H] from `effective_weights`; alive: [H] bool; x: [I] in [0, 1];
    state: SNNState without a leading axis. Returns (output spikes [O] bool, new state).
    """
    n_hidden = alive.shape[-1]
    n_in = x.shape[-1]
    m_in, m_hid, m_out = jnp.split(state.membrane, [n_in, n_in + n_hidden])
    s_in, m_in = lif(m_in, x, params)
    # Inputs act in this sub-step, hidden spikes through the recurrent links one sub-step later.
    # A dead neuron never spikes, whatever the state says.
    source = jnp.concatenate([s_in, state.hidden_spikes & alive]).astype(jnp.float32)
    s_hid, m_hid_new = lif(m_hid, w_eff[:n_hidden] @ source, params)
    s_hid = s_hid & alive
    m_hid = jnp.where(alive, m_hid_new, m_hid)
    s_out, m_out = lif(m_out, w_eff[n_hidden:, n_in:] @ s_hid.astype(jnp.float32), params)
    return s_out, SNNState(jnp.concatenate([m_in, m_hid, m_out]), s_hid)


def rollout(
    net: Networks, x: jax.Array, state: SNNState, params: SNNParams, unroll: int | bool = 1
) -> tuple[jax.Array, SNNState]:
    """One evaluation (`window` sub-steps on the same input) of one classifier.

    net: Networks without a leading axis; x: [I]; state: SNNState without a leading axis;
    `unroll` (static) is passed to the sub-step `lax.scan`.
    Returns (output spike counts [O] int32, new state).
    """
    w_eff = effective_weights(net)

    def body(carry, _):
        counts, st = carry
        spikes, st = step(w_eff, net.node_alive, x, st, params)
        return (counts + spikes, st), None

    (counts, state), _ = jax.lax.scan(
        body,
        (jnp.zeros(N_OUTPUTS, jnp.int32), state),
        None,
        length=params.window,
        unroll=unroll,
    )
    return counts, state


def _lif_packed(
    packed: jax.Array, current: jax.Array, params: SNNParams, alive: jax.Array | None = None
) -> jax.Array:
    """`lif` on packed membranes ([n, B]): unpack, update, pack. Dead neurons keep their value."""
    m = jnp.where(packed == _SPIKED, params.c, packed)
    spiked, m_new = lif(m, current, params)
    out = jnp.where(spiked, _SPIKED, m_new)
    return out if alive is None else jnp.where(alive, out, m)


def _matvec(w: jax.Array, s: jax.Array) -> jax.Array:
    """Per-classifier matvec in classifier-last layout: w [T, K, B], s [K, B] -> [T, B]."""
    return functools.reduce(operator.add, [w[:, k] * s[k] for k in range(s.shape[0])])


def _block_rollout(
    w_t: jax.Array,
    gain: jax.Array,
    packed: jax.Array,
    *,
    x: jax.Array,
    params: SNNParams,
    unroll: int | bool,
) -> tuple[jax.Array, jax.Array]:
    """One evaluation of a block of B classifiers in classifier-last layout.

    w_t: [H+O, I+H, B] weights of the enabled links (unsigned); gain: [H, B] sign of each live
    hidden neuron, 0 for a dead one; packed: [I+H+O, B] packed membranes, the hidden ones carrying
    the spikes of the sub-step before; x: [I]. Returns (counts [O, B] int32, packed [I+H+O, B]).
    """
    n_hidden = gain.shape[0]
    n_in = x.shape[0]
    alive = gain != 0.0
    x_col = x[:, None]

    # The weight slices are taken where they are used, inside the loop, so that XLA reads them
    # from the block's one materialised w_t instead of recomputing the layout change per slice.
    def hidden(p_in, p_hid):
        p_in = _lif_packed(p_in, x_col, params)
        current = _matvec(w_t[:n_hidden, :n_in], (p_in == _SPIKED).astype(jnp.float32)) + _matvec(
            w_t[:n_hidden, n_in:], jnp.where(p_hid == _SPIKED, gain, 0.0)
        )
        return p_in, _lif_packed(p_hid, current, params, alive)

    def output(p_out, p_hid):
        current = _matvec(w_t[n_hidden:, n_in:], jnp.where(p_hid == _SPIKED, gain, 0.0))
        return _lif_packed(p_out, current, params)

    # Iteration k finishes sub-step k-1 (outputs; nothing to finish at k = 0) and runs the inputs
    # and hidden neurons of sub-step k. Every packed array is then a loop carry, which XLA
    # materialises once instead of fusing its computation into each of its users.
    def body(carry, k):
        p_in, p_hid, p_out, counts = carry
        new_out = output(p_out, p_hid)
        spiked = (new_out == _SPIKED) & (k > 0)
        p_out = jnp.where(k > 0, new_out, p_out)
        p_in, p_hid = hidden(p_in, p_hid)
        return (p_in, p_hid, p_out, counts + spiked), None

    p_in, p_hid, p_out = jnp.split(packed, [n_in, n_in + n_hidden])
    init = (p_in, p_hid, p_out, jnp.zeros(p_out.shape, jnp.int32))
    (p_in, p_hid, p_out, counts), _ = jax.lax.scan(
        body, init, jnp.arange(params.window), unroll=unroll
    )
    p_out = output(p_out, p_hid)
    counts = counts + (p_out == _SPIKED)
    return counts, jnp.concatenate([p_in, p_hid, p_out])


def evaluate(
    net: Networks,
    x: jax.Array,
    state: SNNState,
    params: SNNParams,
    chunk: int = DEFAULT_CHUNK,
    unroll: int | bool = 1,
) -> tuple[jax.Array, jax.Array, SNNState]:
    """One evaluation of every classifier of a population on the same input.

    net: Networks with leading axis C; x: [I] in [0, 1]; state: SNNState with leading axis C.
    `chunk` (classifiers per block) and `unroll` (of the sub-step scan) are static tuning knobs.
    Returns (high [C, O] bool, spike counts [C, O] int32, new state): the result of
    ``jax.vmap(rollout, (0, None, 0, None))``. Add a vmap for a leading seed axis.
    """
    n_classifiers, n_targets, n_sources = net.weights.shape
    n_hidden = net.node_alive.shape[-1]
    n_in = n_sources - n_hidden
    block = min(chunk, n_classifiers)
    n_blocks = -(-n_classifiers // block)
    # The small per-neuron arrays are packed and moved classifier-last once for the population.
    # A carried spike is a reset membrane (eq. 3), so (membrane, spike) packs without loss; a
    # dead neuron never spikes, whatever the state says.
    gain_t = jnp.where(net.node_alive, net.node_sign, 0.0).T
    m_hid = state.membrane[:, n_in : n_in + n_hidden]
    m_hid = jnp.where(state.hidden_spikes & net.node_alive, _SPIKED, m_hid)
    packed_t = state.membrane.at[:, n_in : n_in + n_hidden].set(m_hid).T

    def body(i, outs):
        # The last block is shifted back to end at C; its overlap is recomputed from the inputs
        # and written again with the same values, so C need not be a multiple of the block.
        start = jnp.minimum(i * block, n_classifiers - block)
        weights, enabled = (
            jax.lax.dynamic_slice_in_dim(a, start, block, 0) for a in (net.weights, net.enabled)
        )
        # The weights of the enabled links, moved to [target, source, B]. The hidden signs are
        # applied to the spikes instead (same products: sign and spike are exact in float32),
        # which keeps this layout change a plain select-and-transpose.
        w_t = jnp.where(enabled, weights, 0.0).reshape(block, n_targets * n_sources).T
        gain, packed = (
            jax.lax.dynamic_slice_in_dim(a, start, block, 1) for a in (gain_t, packed_t)
        )
        res = _block_rollout(
            w_t.reshape(n_targets, n_sources, block),
            gain,
            packed,
            x=x,
            params=params,
            unroll=unroll,
        )
        return tuple(
            jax.lax.dynamic_update_slice_in_dim(o, r, start, 1)
            for o, r in zip(outs, res, strict=True)
        )

    init = (jnp.zeros((N_OUTPUTS, n_classifiers), jnp.int32), packed_t)
    counts_t, packed_t = jax.lax.fori_loop(0, n_blocks, body, init)
    counts, packed = counts_t.T, packed_t.T
    state = SNNState(
        membrane=jnp.where(packed == _SPIKED, params.c, packed),
        hidden_spikes=packed[:, n_in : n_in + n_hidden] == _SPIKED,
    )
    return counts >= params.high_spikes, counts, state
