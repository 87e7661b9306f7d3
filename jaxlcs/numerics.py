"""Arithmetic whose float32 result does not depend on how many seeds are batched.

Seeds are vmapped, so a per-seed scalar becomes an [S] vector and a per-classifier vector an
[S, C] array, and XLA's CPU code for some operations depends on that shape. Found when seed 1 of
a 6-seed mountain-car run (N = 1000) left the same seed of a 2-seed run after ~700 trials; a
scratch check on a trained population (the step alone and in a batch of 6, this project's CPU
box, jax 0.10.2) then gave the sources one by one:

- a float sum over the population (`jnp.sum` of an [S, C] array over C) is split into partial
  sums that depend on S: for S >= 4, 2 to 14 of S rows differ from the same rows summed alone
  (C = 1104). `tree_sum` adds pairs in a fixed tree of elementwise adds instead. With it the
  first difference moved from step 200 to step 414.
- float32 `jnp.exp` rounds differently for arrays of 3, 5, 6 or 7 elements than for 1, 2, 4, 8,
  16 or 17 (22 of 256 arguments in [-5, 5] differ by an ulp; log, pow, sin, cos, tanh, sigmoid,
  erfinv, sqrt and float64 exp showed no difference). The TCS payoff's e^(-rho t_i) is such a
  per-seed scalar; `decay` computes e^(-rate t) for an integer t from host-rounded powers by
  multiplications alone.
- XLA contracts a product and a sum into a fused multiply-add, and whether it does depends on
  how the step is fused, which depends on the batch shape. No local change removed this one
  (optimisation barriers on the NLMS terms and payoffs did not). `XLA_FLAGS=--xla_cpu_max_isa=AVX`
  takes the FMA instructions away: then the step alone and in a batch of 6 agreed bit for bit
  over 3000 steps. It costs speed (one mountain-car step at N = 1000, 2 seeds: 2.5 against
  1.3-1.5 ms; one LIF rollout of 20000 classifiers: 17-20 against 13-15 ms), so it is opt-in.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

DECAY_BITS = 31  # decay() takes 0 <= t < 2**31


def decay(rate: float, t: jax.Array) -> jax.Array:
    """e^(-rate * t) in float32 for integer t >= 0 (a count of steps or formations) and a python
    float rate >= 0: the product, in bit order, of the float32-rounded factors e^(-rate * 2^b) of
    the bits b set in t. Within ~1e-6 relative of exp (a few float32 roundings; 0 once the true
    value is far below float32's range), and the same in any batch shape."""
    if not rate >= 0.0:
        raise ValueError(f"decay: rate must be >= 0, got {rate!r}")
    t = jnp.asarray(t).astype(jnp.int32)
    out = jnp.ones(t.shape, jnp.float32)
    for b in range(DECAY_BITS):
        factor = math.exp(-rate * float(1 << b))  # float64 on the host, rounded once below
        out = jnp.where(((t >> b) & 1) == 1, out * jnp.float32(factor), out)
    return out


def tree_sum(x: jax.Array, axis: int = -1) -> jax.Array:
    """Sum of float x over one axis by a fixed pairwise tree: zero-pad the axis to a power of two,
    then add its halves elementwise until one element is left. The same in any batch shape
    (elementwise adds round the same everywhere), unlike `jnp.sum`'s shape-dependent partial
    sums; within a few ulps of it."""
    x = jnp.moveaxis(x, axis, -1)
    n = x.shape[-1]
    size = 1 << max(n - 1, 0).bit_length()
    # The padding is not materialised: at a level of `size` entries of which the first n are
    # real, entry i < size / 2 is x[i] + x[i + size/2] where both are real and x[i] + 0 where
    # the second is padding (the same value as the padded sum's, -0 turned into +0 included).
    while size > 1:
        half = size // 2
        if n > half:
            paired = x[..., : n - half] + x[..., half:n]
            x = jnp.concatenate([paired, x[..., n - half : half] + 0.0], axis=-1)
            n = half
        else:
            x = x + 0.0
        size = half
    return x[..., 0]


def reciprocal32(v: float) -> float:
    """1 / v rounded once in float32: the constant XLA's simplifier puts in place of a division
    by the constant v (and the native set update's 1 / eps0)."""
    return float(np.float32(1.0) / np.float32(v))


def float32_at_least(x: float) -> float:
    """The smallest float32 value >= x (x rounded up to float32), as a python float."""
    v = np.float32(x)
    if float(v) < x:
        v = np.nextafter(v, np.float32(np.inf))
    return float(v)


def float32_at_most(x: float) -> float:
    """The largest float32 value <= x (x rounded down to float32), as a python float."""
    v = np.float32(x)
    if float(v) > x:
        v = np.nextafter(v, np.float32(-np.inf))
    return float(v)
