"""The self-adaptive, constructivist GA without crossover, host side (SPEC 1.12-1.16, §3).

Everything here runs on the host, on ONE classifier's genome at a time (or on one action set), and
takes its randomness from a `numpy.random.Generator` passed in, so a run is reproducible from one
seed. The device side (insertion into free slots, the identical-classifier merge check of SPEC 1.15,
deletion) gathers the parents' rows with `genome_from_rows`, calls `mutate`, and scatters the
offspring back with `stack_genomes`; `deletion_votes` is the numpy reference for its JAX port.

The network layout is `population.Networks` for one classifier: links ``[target, source]`` with
targets the H hidden neurons then the O outputs and sources the I inputs then the H hidden neurons.
Every operator keeps the canonical form (disabled links weight 0, dead neurons sign +1 and bias 0)
so that equal networks compare equal element by element (SPEC 1.15).

Choices tagged [A] (SPEC §8.5):
- 3.3: the weight step is U(-s, s) (or N(0, s)), s = `config.mutation_size` (or the offspring's
  mu with `mutation_scale="mu"`, as [XF] does), then clamped to
  [0, 1] (SNN) or [-1, 1] (MLP). MLP biases of alive hidden neurons and of the outputs mutate like
  weights, with probability mu each, clamped to [-1, 1] (SPEC 2.2 [A]).
- 3.4: a new neuron takes the lowest free hidden slot, so the same growth gives the same layout.
  Its legal links (for the SNN also hidden->hidden to and from the other alive neurons, and its
  self-loop) are each enabled with p = `config.new_link_p`, weight U[0, 1] (SNN) or U[-1, 1] (MLP);
  an MLP neuron gets a U[-1, 1] bias. Growth past `max_hidden` and removal of the last neuron are
  refused and reported; the refused event still counts as the constructivism event drawn.
- 3.5: each live legal link flips independently with probability tau (per link; with
  `connection_selection="per_network"`, one random live link flips with probability tau). A
  re-enabled link gets weight U[0, 1] (SNN) or U[-1, 1] (MLP).
- The rate floor is `config.rate_min` rounded up to float32, so stored rates are >= rate_min;
  mu's ceiling `config.mu_max` (1 unless an ablation lowers it) is rounded down, so mu <= mu_max
  (`population.rate_bounds`, which the birth of covering networks shares).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from jaxlcs.config import XCSFConfig
from jaxlcs.population import (
    MU,
    N_OUTPUTS,
    N_RATES,
    OMEGA,
    PSI,
    TAU,
    Networks,
    legal_links,
    live_links,
    rate_bounds,
)

Construct = Literal["none", "add", "remove"]


@dataclass(frozen=True, eq=False)
class Genome:
    """One classifier's genome (host side, numpy). H = max_hidden, O = 3:

    weights:    [H+O, I+H] float32, link s -> t at [t, s]
    enabled:    [H+O, I+H] bool
    bias:       [H+O] float32 (MLP biases; 0 for the SNN)
    node_alive: [H] bool
    node_sign:  [H] float32, +1 excitatory / -1 inhibitory (always +1 for the MLP)
    rates:      [4] float32, (mu, psi, omega, tau) in [rate_min, 1] (SPEC 3.2)

    Compare with `genome_equal` (element by element, SPEC 1.15), not `==`.
    """

    weights: np.ndarray
    enabled: np.ndarray
    bias: np.ndarray
    node_alive: np.ndarray
    node_sign: np.ndarray
    rates: np.ndarray


@dataclass(frozen=True)
class MutationReport:
    """What `mutate` did to one offspring.

    n_weights_mutated: enabled links drawn for a weight step (3.3); clamping may leave one equal.
    n_biases_mutated:  MLP biases drawn for a step (3.3 [A]); always 0 for the SNN.
    construct:         the constructivism event drawn (3.4): "none", "add" or "remove".
    neuron:            hidden slot added or removed, -1 if none or refused.
    growth_refused:    "add" drawn with all max_hidden slots alive.
    removal_refused:   "remove" drawn with one alive hidden neuron (H >= 1, SPEC 2.1).
    n_links_flipped:   live legal links flipped by connection selection (3.5).
    network_changed:   the network (weights, enabled, bias, node_alive, node_sign) differs from
                       the parent's element by element; False: 3.3-3.5 left it unchanged (SPEC 3.6).
    changed:           the whole genome, rates included, differs from the parent's, i.e.
                       ``not genome_equal(child, parent)``. The rates move under 3.2 unless all four
                       stay clamped, so this is almost always True; SPEC 1.15 merges on whole-genome
                       equality against the population, which the caller checks.
    """

    n_weights_mutated: int
    n_biases_mutated: int
    construct: Construct
    neuron: int
    growth_refused: bool
    removal_refused: bool
    n_links_flipped: int
    network_changed: bool
    changed: bool


def _networks_equal(a: Genome, b: Genome) -> bool:
    return (
        np.array_equal(a.weights, b.weights)
        and np.array_equal(a.enabled, b.enabled)
        and np.array_equal(a.bias, b.bias)
        and np.array_equal(a.node_alive, b.node_alive)
        and np.array_equal(a.node_sign, b.node_sign)
    )


def genome_equal(a: Genome, b: Genome) -> bool:
    """Host side. Whole-genome equality (SPEC 1.15): weights, topology, node types, flags, rates."""
    return _networks_equal(a, b) and np.array_equal(a.rates, b.rates)


def genome_from_rows(net_rows: Networks, rates_rows: np.ndarray, i: int) -> Genome:
    """Host side. Copy classifier `i` out of population arrays (gather for SPEC 3.1).

    net_rows: Networks whose fields have a leading classifier axis ([C, H+O, I+H], ...), numpy
    views or device arrays; rates_rows: [C, 4]. Only row `i` is read, and the copy owns its memory.
    """
    return Genome(
        weights=np.array(net_rows.weights[i], dtype=np.float32),
        enabled=np.array(net_rows.enabled[i], dtype=bool),
        bias=np.array(net_rows.bias[i], dtype=np.float32),
        node_alive=np.array(net_rows.node_alive[i], dtype=bool),
        node_sign=np.array(net_rows.node_sign[i], dtype=np.float32),
        rates=np.array(rates_rows[i], dtype=np.float32),
    )


def stack_genomes(genomes: Sequence[Genome]) -> tuple[Networks, np.ndarray]:
    """Host side. Stack n genomes into population-shaped rows for the device scatter (SPEC 1.15).

    Returns (net, rates): Networks of numpy fields with leading axis n (weights [n, H+O, I+H], ...)
    and rates [n, 4].
    """
    if not genomes:
        raise ValueError("stack_genomes needs at least one genome")
    net = Networks(
        weights=np.stack([g.weights for g in genomes]),
        enabled=np.stack([g.enabled for g in genomes]),
        bias=np.stack([g.bias for g in genomes]),
        node_alive=np.stack([g.node_alive for g in genomes]),
        node_sign=np.stack([g.node_sign for g in genomes]),
    )
    return net, np.stack([g.rates for g in genomes])


def select_parents(rng: np.random.Generator, fitness: np.ndarray) -> tuple[int, int]:
    """Host side. Two independent fitness-proportional roulette picks over [A] (SPEC 1.13).

    fitness: [k] >= 0, the action set's members. Returns two indices into it (they may coincide).
    If all fitness is 0, both picks are uniform.
    """
    f = np.asarray(fitness, dtype=np.float64)
    if f.ndim != 1 or f.size == 0:
        raise ValueError(f"fitness must be a non-empty 1-D array, got shape {f.shape}")
    if not np.all(np.isfinite(f)) or np.any(f < 0):
        raise ValueError("fitness must be finite and >= 0")
    total = f.sum()
    p = f / total if total > 0 else None
    i, j = rng.choice(f.size, size=2, p=p)
    return int(i), int(j)


def offspring_params(
    parent_error: float, parent_fitness: float, parent_num: int, parent_as: float, t: float
) -> dict[str, float | int]:
    """Host side. Parameters of one offspring (SPEC 1.14, [XF] `ea_init_offspring`).

    Keys are the `Population` field names. The prediction weights are copied from the parent's row
    by the caller.
    """
    if parent_num < 1:
        raise ValueError(f"parent_num must be >= 1, got {parent_num!r}")
    return {
        "error": float(parent_error),
        "fitness": 0.1 * float(parent_fitness) / parent_num,
        "exp": 0.0,
        "num": 1,
        "as_size": float(parent_as),
        "ts": float(t),
    }


def should_run_ga(t: float, ts: np.ndarray, num: np.ndarray, theta_ga: float) -> bool:
    """Host side. GA trigger of SPEC 1.12: t - (numerosity-weighted mean ts over [A]) > theta_GA.

    ts, num: [k] for the action set's members.
    """
    num = np.asarray(num, dtype=np.float64)
    total = num.sum()
    if total <= 0:
        raise ValueError("the action set's numerosities must sum to > 0")
    mean_ts = float(np.dot(np.asarray(ts, dtype=np.float64), num) / total)
    return t - mean_ts > theta_ga


def deletion_votes(
    as_size: np.ndarray,
    num: np.ndarray,
    fitness: np.ndarray,
    exp: np.ndarray,
    alive: np.ndarray,
    theta_del: float,
    delta: float,
) -> np.ndarray:
    """Host side; the reference for the device port. Deletion votes (SPEC 1.16, [XF] cl_del_vote).

    All inputs [C] over the population's slots. vote = as·num, times F̄/(F/num) if exp > θ_del and
    F/num < δ·F̄, where F̄ = ΣF/Σnum over the alive slots. Dead slots vote 0; with no alive slot every
    vote is 0. F/num is floored at the smallest normal float32 [A] so that a zero-fitness
    classifier gets a large finite vote rather than inf. Returns votes [C] float64.
    """
    alive = np.asarray(alive, dtype=bool)
    num = np.where(alive, np.asarray(num, dtype=np.float64), 0.0)
    fit = np.where(alive, np.asarray(fitness, dtype=np.float64), 0.0)
    total_num = num.sum()
    if total_num <= 0:
        return np.zeros(alive.shape, np.float64)
    mean_fit = fit.sum() / total_num
    micro_fit = np.maximum(
        np.divide(fit, num, out=np.zeros_like(fit), where=num > 0), np.finfo(np.float32).tiny
    )
    vote = np.asarray(as_size, dtype=np.float64) * num
    weak = (np.asarray(exp, dtype=np.float64) > theta_del) & (micro_fit < delta * mean_fit)
    vote = np.where(weak, vote * mean_fit / micro_fit, vote)
    return np.where(alive, vote, 0.0)


@functools.cache
def _legal(kind: str, n_inputs: int, max_hidden: int) -> np.ndarray:
    legal = legal_links(kind, n_inputs, max_hidden)
    legal.flags.writeable = False
    return legal


def _weight_step(
    rng: np.random.Generator, config: XCSFConfig, shape: tuple[int, ...], mu: float
) -> np.ndarray:
    """SPEC 3.3 [A]: U(-s, s) or N(0, s) steps with s = config.mutation_size, or s = mu (the
    offspring's adapted rate) when config.mutation_scale == "mu"."""
    s = mu if config.mutation_scale == "mu" else config.mutation_size
    if config.mutation_distribution == "normal":
        return rng.normal(0.0, s, shape)
    return rng.uniform(-s, s, shape)


def _check_shapes(genome: Genome, config: XCSFConfig, n_inputs: int) -> None:
    h = config.max_hidden
    want = {
        "weights": (h + N_OUTPUTS, n_inputs + h),
        "enabled": (h + N_OUTPUTS, n_inputs + h),
        "bias": (h + N_OUTPUTS,),
        "node_alive": (h,),
        "node_sign": (h,),
        "rates": (N_RATES,),
    }
    for name, shape in want.items():
        got = getattr(genome, name).shape
        if got != shape:
            raise ValueError(f"genome.{name} must have shape {shape}, got {got}")
    if not genome.node_alive.any():
        raise ValueError("genome must have at least one alive hidden neuron (SPEC 2.1)")


def mutate(
    rng: np.random.Generator, genome: Genome, config: XCSFConfig, n_inputs: int
) -> tuple[Genome, MutationReport]:
    """Host side. One offspring from a copy of its parent by SPEC 3.2-3.5, in [P]'s order.

    genome: the parent (not modified), shaped for `config.max_hidden` and `n_inputs` (see `Genome`).
    Each step uses the rates as 3.2 left them (the offspring "mutates itself by this value", [P]).
    Returns (offspring, MutationReport). The [A] choices are listed in the module docstring.
    """
    _check_shapes(genome, config, n_inputs)
    snn = config.net == "snn"
    w_lo = 0.0 if snn else -1.0  # SNN weights stay >= 0 (SPEC 2.3), MLP in [-1, 1] (SPEC 2.2)
    legal = _legal(config.net, n_inputs, config.max_hidden)
    shape = genome.weights.shape

    weights = genome.weights.astype(np.float64)
    enabled = genome.enabled.copy()
    bias = genome.bias.astype(np.float64)
    alive = genome.node_alive.copy()
    sign = genome.node_sign.copy()

    # 3.2: log-normal self-adaptation of each rate, clamped to [rate_min, 1] ([XF] sam.c); mu's
    # ceiling is lower under the mu_max ablation.
    step = np.exp(rng.standard_normal(N_RATES))
    lo, hi = rate_bounds(config.rate_min, config.mu_max)
    rates = np.clip(genome.rates.astype(np.float64) * step, lo, hi)
    rates = rates.astype(np.float32)
    mu, psi, omega, tau = (float(rates[k]) for k in (MU, PSI, OMEGA, TAU))

    # 3.3: each enabled weight steps with probability mu; disabled links stay 0 (canonical form).
    hit = enabled & (rng.random(shape) < mu)
    weights = np.where(
        hit, np.clip(weights + _weight_step(rng, config, shape, mu), w_lo, 1.0), weights
    )
    n_bias = 0
    if not snn:
        # SPEC 2.2 [A]: MLP biases of alive hidden neurons and of the outputs mutate like weights.
        bias_alive = np.concatenate([alive, np.ones(N_OUTPUTS, bool)])
        bias_hit = bias_alive & (rng.random(bias.shape) < mu)
        bias = np.where(
            bias_hit, np.clip(bias + _weight_step(rng, config, bias.shape, mu), -1.0, 1.0), bias
        )
        n_bias = int(bias_hit.sum())

    # 3.4: at most one constructivism event, add with probability omega, else remove.
    construct: Construct = "none"
    neuron = -1
    growth_refused = removal_refused = False
    if rng.random() < psi:
        if rng.random() < omega:
            construct = "add"
            free = np.flatnonzero(~alive)
            if free.size == 0:
                growth_refused = True  # padded to max_hidden (config.py)
            else:
                neuron = int(free[0])
                alive[neuron] = True
                # [P]: a new SNN neuron is excitatory or inhibitory 50/50; MLP units are all +1.
                if snn and rng.random() < 0.5:
                    sign[neuron] = -1.0
                own = np.zeros(shape, bool)
                own[neuron, :] = True
                own[:, n_inputs + neuron] = True
                draw = rng.random(shape) < config.new_link_p
                new = own & live_links(legal, alive, n_inputs) & draw
                enabled |= new
                weights = np.where(new, rng.uniform(w_lo, 1.0, shape), weights)
                if not snn:
                    bias[neuron] = rng.uniform(-1.0, 1.0)
        else:
            construct = "remove"
            alive_idx = np.flatnonzero(alive)
            if alive_idx.size <= 1:
                removal_refused = True  # H >= 1 always (SPEC 2.1, 3.4)
            else:
                neuron = int(alive_idx[rng.integers(alive_idx.size)])
                alive[neuron] = False
                # Canonical form: the dead neuron's links off (their weights are zeroed with
                # every disabled link after 3.5), sign +1, bias 0.
                enabled[neuron, :] = False
                enabled[:, n_inputs + neuron] = False
                sign[neuron] = 1.0
                bias[neuron] = 0.0

    # 3.5: connection selection [A]: each live legal link flips with probability tau
    # ("per_link"), or one uniformly chosen live legal link flips with probability tau
    # ("per_network").
    live = live_links(legal, alive, n_inputs)
    if config.connection_selection == "per_link":
        flip = live & (rng.random(shape) < tau)
    else:
        flip = np.zeros(shape, bool)
        candidates = np.flatnonzero(live)
        if candidates.size and rng.random() < tau:
            flip.flat[candidates[rng.integers(candidates.size)]] = True
    switched_on = flip & ~enabled
    enabled ^= flip
    weights = np.where(switched_on, rng.uniform(w_lo, 1.0, shape), weights)
    weights = np.where(enabled, weights, 0.0)  # disabled links hold 0 (canonical form)

    child = Genome(
        weights=weights.astype(np.float32),
        enabled=enabled,
        bias=bias.astype(np.float32),
        node_alive=alive,
        node_sign=sign,
        rates=rates,
    )
    network_changed = not _networks_equal(child, genome)
    report = MutationReport(
        n_weights_mutated=int(hit.sum()),
        n_biases_mutated=n_bias,
        construct=construct,
        neuron=neuron,
        growth_refused=growth_refused,
        removal_refused=removal_refused,
        n_links_flipped=int(flip.sum()),
        network_changed=network_changed,
        changed=network_changed or not np.array_equal(child.rates, genome.rates),
    )
    return child, report
