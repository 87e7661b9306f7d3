"""Tabular Q-learning on the grid world, the paper's baseline (SPEC 6; [P] Sect. 6 eq. 5, Sect. 8).

The table is indexed by cells of the *perceived* position, ``floor(x~ * (1 / step))`` per axis
(eq. 5), clipped to the last cell, so 21 x 21 cells at step 0.05 and 201 x 201 at 0.005 (SPEC 6.1).
Q starts at 0 and gamma is 0.99 [P].

Trials follow the LCS's alternation (SPEC 1.1, 6.2): explore, exploit, probe, explore, exploit,
probe, ... where

- explore trials act by the explore policy (epsilon-greedy by default) and learn;
- exploit trials act greedily and learn too, the analogue of SPEC 1.18 (exploit trials update
  parameters, only the GA is skipped); `exploit_learns=False` gives the other reading;
- probe trials start from `env.reset_probe` (0.25, 0.25 jittered), act greedily, and never learn.

Greedy choices break ties uniformly at random, so an unvisited cell (all Q = 0) is a random step.
Update: Q(s,a) += alpha (r + gamma max_a' Q(s',a') - Q(s,a)), with no bootstrap when the step
reached the goal (SPEC 6.2). A trial cut at the cap is not a terminal state, so it bootstraps.

Device side: `make_chunk` gives one jitted function that runs a block of trial pairs for S seeds:
pairs and the three trials of a pair in `lax.scan`, moves (one seed's move, vmapped over seeds) in
a `lax.while_loop` until every seed's env is `done` (goal or trial cap). Host side: `run` seeds the
keys (`jax.random.key(seed)` per seed), calls the chunks in turn, carrying the state, and scores
stability with `jaxlcs.metrics.time_to_stability`. Seeds do not interact, so a seed's results are
bit-identical whatever batch it runs in and however the trials are chunked (see `make_chunk` for
the one arithmetic detail this needs).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache, partial

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.gridworld import optimal_steps
from jaxlcs.metrics import STABILITY_WINDOW, time_to_stability

N_ACTIONS = 4  # N, E, S, W (SPEC 2.6)
POLICIES = ("epsilon-greedy", "roulette")
EXPLORE, EXPLOIT, PROBE = TRIAL_KINDS = (0, 1, 2)  # the trials of one pair, in order


@dataclass(frozen=True)
class QLearningConfig:
    """Q-learner settings. gamma is the paper's (SPEC 0); the rest are [A] choices (SPEC 6.2).

    policy: explore-trial action choice. "epsilon-greedy" takes a uniform random action with
    probability `epsilon`, else greedy; "roulette" picks with probability proportional to
    max(Q, 0), uniformly when all are 0, as the LCS's explore roulette does (SPEC 1.6).
    """

    alpha: float = 0.2
    gamma: float = 0.99
    epsilon: float = 0.1
    policy: str = "epsilon-greedy"
    exploit_learns: bool = True

    def __post_init__(self) -> None:
        _check_unit("alpha", self.alpha, lo_open=True)
        _check_unit("gamma", self.gamma, lo_open=True)
        _check_unit("epsilon", self.epsilon)
        if self.policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES}, got {self.policy!r}")
        if not isinstance(self.exploit_learns, bool):
            raise ValueError(f"exploit_learns must be a bool, got {self.exploit_learns!r}")


def _check_unit(name: str, value, lo_open: bool = False) -> None:
    """Raise ValueError naming `name` unless value is a number in [0, 1] (or (0, 1])."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and not math.isnan(value)
    if not ok or not (0.0 < value if lo_open else 0.0 <= value) or value > 1.0:
        raise ValueError(f"{name} must be in {'(' if lo_open else '['}0, 1], got {value!r}")


@struct.dataclass
class QState:
    """One seed's learner: q [cells*cells, 4] float32 (row ix*cells + iy) and its PRNG key."""

    q: jax.Array
    key: jax.Array


@struct.dataclass
class PairRecord:
    """What one trial pair leaves behind; each leaf is int32/bool [S, P] for S seeds, P pairs.

    explore_steps, exploit_steps, probe_steps: moves taken (the cap if it was hit).
    exploit_optimal_steps, probe_optimal_steps: n* from the trial's true start (SPEC 5.1).
    probe_optimal: the probe reached the goal in exactly n* moves (SPEC 5.2).
    """

    explore_steps: jax.Array
    exploit_steps: jax.Array
    exploit_optimal_steps: jax.Array
    probe_steps: jax.Array
    probe_optimal_steps: jax.Array
    probe_optimal: jax.Array


@dataclass(frozen=True)
class QLearningResult:
    """Host-side result of `run` for S seeds over P = n_trials / 2 trial pairs.

    seeds: [S] int; curves: PairRecord of numpy [S, P]; q: [S, cells*cells, 4] final tables;
    stability: [S] int32 trial index (explore + exploit, 0-based) opening the first streak of
    `STABILITY_WINDOW` optimal probes, -1 if none; stabilised: [S] bool.
    """

    seeds: np.ndarray
    curves: PairRecord
    q: np.ndarray
    stability: np.ndarray
    stabilised: np.ndarray


def grid_cells(step: float) -> int:
    """Host side: cells per axis, floor(1 / step) + 1 (21 at 0.05, 201 at 0.005; SPEC 6.1)."""
    return math.floor(1.0 / step + 1e-6) + 1


def cell_index(obs: jax.Array, step: float | jax.Array, cells: int) -> jax.Array:
    """Device side: flat cell of a perceived position obs [2] in [0, 1]^2, int32 scalar.

    eq. 5 as printed, floor(x~ * (1 / step)), clipped so that x~ = 1 falls in the last cell.
    """
    ij = jnp.clip(jnp.floor(obs * (1.0 / step)).astype(jnp.int32), 0, cells - 1)
    return ij[0] * cells + ij[1]


def _choose(key: jax.Array, q_row: jax.Array, explore, policy: str, epsilon) -> jax.Array:
    """One seed's action from q_row [4]: the explore policy if `explore` (bool []), else greedy.

    Greedy takes the argmax with ties broken uniformly at random (a uniform score per tied
    action). One uniform draw serves every choice, which keeps the compiled step small.
    """
    u = jax.random.uniform(key, (2 + N_ACTIONS,))
    greedy = jnp.argmax(jnp.where(q_row == q_row.max(), u[2:], -1.0))
    if policy == "roulette":
        # SPEC 1.6: probability proportional to max(Q, 0), uniform when all are 0.
        w = jnp.maximum(q_row, 0.0)
        w = jnp.where(w.sum() > 0, w, 1.0)
        cdf = jnp.cumsum(w) / w.sum()
        other = jnp.minimum(jnp.sum(cdf <= u[1]), N_ACTIONS - 1)
    else:
        random_action = jnp.minimum((u[1] * N_ACTIONS).astype(jnp.int32), N_ACTIONS - 1)
        other = jnp.where(u[0] < epsilon, random_action, greedy)
    return jnp.where(explore, other, greedy)


def make_chunk(
    env, params, cfg: QLearningConfig, n_pairs: int
) -> Callable[[QState], tuple[QState, PairRecord]]:
    """Device side: a jitted function running `n_pairs` trial pairs for a batch of seeds.

    env, params: an `envs.make("gridworld...")` pair (reset, reset_probe, step; n* from
    `envs.gridworld.optimal_steps`).
    The returned function maps QState with leaves [S, ...] to (QState [S, ...], PairRecord [S, P]).
    Configurations that differ only in params, alpha, gamma or epsilon share one compiled kernel.
    """
    kernel = _kernel(env, grid_cells(float(params.step)), n_pairs, cfg.policy, cfg.exploit_learns)
    # alpha and gamma enter as divisions by their reciprocals, given per seed as data. XLA's CPU
    # backend contracts a*b + c into one FMA wherever it fuses the two, and what it fuses depends
    # on the batch shape, so plain products would move a seed's Q values by an ulp with its batch.
    # A division is never contracted, and a divisor that is per-seed data (not a constant or a
    # broadcast) is not rewritten into a product with its reciprocal.
    coef = np.array([1.0 / cfg.alpha, 1.0 / cfg.gamma, cfg.epsilon], np.float32)
    return lambda states: kernel(states, np.tile(coef, (states.q.shape[0], 1)), params)


@cache
def _kernel(env, cells: int, n_pairs: int, policy: str, exploit_learns: bool) -> Callable:
    """The jitted chunk `(QState [S], coef [S, 3], params) -> (QState, PairRecord [S, P])`.

    One move is written for one seed and vmapped; the step loop runs over the whole batch until
    every seed's trial is done, and a finished seed's moves change nothing. (A while loop inside
    the vmap would instead re-select every seed's whole Q table on every move.) The three trials
    of a pair are one scan over the trial kind, so the trial loop is compiled once.
    """

    def move(coef, params, q, key, obs, state, active, steps, truncated, explore, learn):
        """One seed's move: coef [3] = (1/alpha, 1/gamma, epsilon), q [cells*cells, 4], obs [2]."""
        key, k_act, k_env = jax.random.split(key, 3)
        s = cell_index(obs, params.step, cells)
        action = _choose(k_act, q[s], explore, policy, coef[2]).astype(jnp.int32)
        obs2, state2, reward, done, info = env.step(k_env, state, action, params)
        # SPEC 6.2: no bootstrap at the goal; a cut at the trial cap bootstraps as usual.
        goal = done & ~info["truncated"]
        future = jnp.where(goal, 0.0, q[cell_index(obs2, params.step, cells)].max())
        target = reward + future / coef[1]
        delta = jnp.where(active & learn, (target - q[s, action]) / coef[0], 0.0)
        q = q.at[s, action].add(delta)

        def keep(new, old):
            return jnp.where(active, new, old)

        return (
            q,
            key,
            keep(obs2, obs),
            jax.tree.map(keep, state2, state),
            active & ~done,
            keep(info["steps"], steps),
            keep(info["truncated"], truncated),
        )

    batched_move = jax.vmap(move, in_axes=(0, None) + (0,) * 7 + (None, None))

    def trial(coef, params, q, keys, kind):
        """One trial of `kind` for every seed: coef [S, 3], q [S, cells*cells, 4], keys [S]."""
        k_reset, k_loop = jnp.moveaxis(jax.vmap(jax.random.split)(keys), 1, 0)
        obs, state = jax.lax.cond(
            kind == PROBE,
            jax.vmap(lambda k: env.reset_probe(k, params)),
            jax.vmap(lambda k: env.reset(k, params)),
            k_reset,
        )
        explore = kind == EXPLORE
        learn = explore | ((kind == EXPLOIT) & exploit_learns)
        n_star = optimal_steps(state.pos, params)
        batch = keys.shape[0]
        carry = (
            q,
            k_loop,
            obs,
            state,
            jnp.ones(batch, bool),
            jnp.zeros(batch, jnp.int32),
            jnp.zeros(batch, bool),
        )
        # Bounded: the env ends every trial at its cap (`done`).
        q, _, _, _, _, steps, truncated = jax.lax.while_loop(
            lambda c: c[4].any(), lambda c: batched_move(coef, params, *c, explore, learn), carry
        )
        return q, (steps, n_star, ~truncated & (steps == n_star))

    def pair(coef, params, qs: QState) -> tuple[QState, PairRecord]:
        keys = jax.vmap(partial(jax.random.split, num=1 + len(TRIAL_KINDS)))(qs.key)
        key, trial_keys = keys[:, 0], jnp.moveaxis(keys[:, 1:], 1, 0)
        q, (steps, n_star, optimal) = jax.lax.scan(
            lambda q, x: trial(coef, params, q, *x), qs.q, (trial_keys, jnp.array(TRIAL_KINDS))
        )
        record = PairRecord(
            explore_steps=steps[EXPLORE],
            exploit_steps=steps[EXPLOIT],
            exploit_optimal_steps=n_star[EXPLOIT],
            probe_steps=steps[PROBE],
            probe_optimal_steps=n_star[PROBE],
            probe_optimal=optimal[PROBE],
        )
        return QState(q, key), record

    @jax.jit
    def chunk(qs: QState, coef: jax.Array, params) -> tuple[QState, PairRecord]:
        qs, records = jax.lax.scan(lambda c, _: pair(coef, params, c), qs, None, length=n_pairs)
        return qs, jax.tree.map(lambda x: jnp.moveaxis(x, 0, 1), records)  # [P, S] -> [S, P]

    return chunk


def init_states(seeds: Sequence[int], cells: int) -> QState:
    """Host side: QState [S, ...] with Q = 0 (SPEC 6.1) and key jax.random.key(seed) per seed."""
    keys = jnp.stack([jax.random.key(int(s)) for s in seeds])
    return QState(q=jnp.zeros((len(seeds), cells * cells, N_ACTIONS), jnp.float32), key=keys)


def run(
    seeds: Sequence[int],
    env,
    params,
    cfg: QLearningConfig,
    n_trials: int,
    chunk_trials: int = 100,
    on_chunk: Callable[[int], None] | None = None,
) -> QLearningResult:
    """Host side: `n_trials` explore + exploit trials (plus a probe after each exploit) per seed.

    n_trials and chunk_trials must be even (one explore and one exploit trial per pair). Each chunk
    of `chunk_trials` trials is one device call; `on_chunk(trials_done_in_chunk)` runs after each,
    e.g. a tqdm bar's `update`.
    """
    for name, value in (("n_trials", n_trials), ("chunk_trials", chunk_trials)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 2 or value % 2:
            raise ValueError(f"{name} must be an even integer >= 2, got {value!r}")
    env.validate_params(params)  # on the host: inside the kernel params are traced
    n_pairs, chunk_pairs = n_trials // 2, chunk_trials // 2
    states = init_states(seeds, grid_cells(float(params.step)))
    records = []
    for start in range(0, n_pairs, chunk_pairs):
        size = min(chunk_pairs, n_pairs - start)
        states, record = make_chunk(env, params, cfg, size)(states)  # compiled once per size
        records.append(jax.device_get(record))
        if on_chunk is not None:
            on_chunk(2 * size)
    curves = jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *records)
    stability, stabilised = time_to_stability(curves.probe_optimal, STABILITY_WINDOW)
    return QLearningResult(
        seeds=np.asarray(seeds),
        curves=curves,
        q=np.asarray(states.q),
        stability=stability,
        stabilised=stabilised,
    )
