"""Tabular Q-learning on the grid world, the paper's baseline (SPEC 6; [P] Sect. 6 eq. 5, Sect. 8).

The table is indexed by cells of the *perceived* position, ``floor(x~ * (1 / step))`` per axis
(eq. 5), clipped to the last cell, so 21 x 21 cells at step 0.05 and 201 x 201 at 0.005 (SPEC 6.1).
Q starts at 0 and gamma is 0.99 [P].

Trials follow the LCS's alternation (SPEC 1.1, 6.2): explore, exploit, probe, explore, exploit,
probe, ... where

- explore trials act by the explore policy (uniformly random actions by default) and learn;
- exploit trials act greedily and, by default, do not learn; `exploit_learns=True` gives the
  analogue of SPEC 1.18 (exploit trials update parameters, only the GA is skipped);
- probe trials start from `env.reset_probe` (0.25, 0.25 jittered), act greedily, and never learn.

Greedy choices break ties to the first maximal action (N, E, S, W order) by default, or uniformly
at random (`ties="random"`). Update: Q(s,a) += alpha (r + gamma max_a' Q(s',a') - Q(s,a)), with no
bootstrap when the step reached the goal (SPEC 6.2). A trial cut at the cap is not a terminal
state, so it bootstraps.

The defaults are the reading under which the paper's time to stability, 82.6 trials on the 0.05
grid, is reproduced (docs/readings.md): uniform random exploration, alpha = 0.1, first-action
ties, exploit trials that do not learn, a probe optimal when it reaches the goal within n* of the
unjittered probe start (`optimal="unjittered"`), and trials long enough never to be cut (the
experiment passes a grid with a 100000-move cap). Explore and exploit trials end at the env's cap
(`GridParams.max_steps`); probes end at `probe_max_steps` (None: the same cap). A greedy probe can
loop forever, so it needs a cap; any cap >= n* leaves which probes are optimal unchanged, since an
optimal probe takes at most n* moves.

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

from envs.gridworld import PROBE_START, optimal_steps
from jaxlcs.metrics import STABILITY_WINDOW, time_to_stability

N_ACTIONS = 4  # N, E, S, W (SPEC 2.6)
POLICIES = ("uniform", "epsilon-greedy", "roulette")
TIES = ("first", "random")
OPTIMAL_RULES = ("unjittered", "exact")
EXPLORE, EXPLOIT, PROBE = TRIAL_KINDS = (0, 1, 2)  # the trials of one pair, in order


@dataclass(frozen=True)
class QLearningConfig:
    """Q-learner settings. gamma is the paper's (SPEC 0); the rest are [A] choices (SPEC 6.2),
    defaulting to the reading that reproduces [P]'s 82.6 trials (module docstring).

    policy: explore-trial action choice. "uniform" takes a uniformly random action; "epsilon-greedy"
    takes a uniform random action with probability `epsilon` (used by no other policy), else
    greedy; "roulette" picks with probability proportional to max(Q, 0), uniformly when all are 0,
    as the LCS's explore roulette does (SPEC 1.6).
    ties: how greedy choices break ties, "first" (the first maximal action in N, E, S, W order) or
    "random" (uniformly among the maximal actions).
    exploit_learns: whether exploit trials update Q (probes never do).
    optimal: when a probe counts as optimal, "unjittered" (it reaches the goal in at most n* moves
    of the unjittered probe start, `envs.gridworld.PROBE_START`: 29 at step 0.05) or "exact" (it
    reaches the goal in exactly n* moves of its jittered start, SPEC 5.2).
    probe_max_steps: the probes' move cap, an int >= 1; None: the env's `max_steps`.
    """

    alpha: float = 0.1
    gamma: float = 0.99
    epsilon: float = 0.1
    policy: str = "uniform"
    ties: str = "first"
    exploit_learns: bool = False
    optimal: str = "unjittered"
    probe_max_steps: int | None = None

    def __post_init__(self) -> None:
        _check_unit("alpha", self.alpha, lo_open=True)
        _check_unit("gamma", self.gamma, lo_open=True)
        _check_unit("epsilon", self.epsilon)
        _check_choice("policy", self.policy, POLICIES)
        _check_choice("ties", self.ties, TIES)
        _check_choice("optimal", self.optimal, OPTIMAL_RULES)
        if not isinstance(self.exploit_learns, bool):
            raise ValueError(f"exploit_learns must be a bool, got {self.exploit_learns!r}")
        cap = self.probe_max_steps
        if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int) or cap < 1):
            raise ValueError(f"probe_max_steps must be None or an int >= 1, got {cap!r}")


def _check_choice(name: str, value, allowed: tuple[str, ...]) -> None:
    """Raise ValueError naming `name` and the allowed values unless value is one of them."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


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
    probe_unjittered_steps: n* from the unjittered probe start (the same in every pair).
    probe_goal: the probe reached the goal (was not cut at its cap).
    probe_optimal: the probe counts as optimal under the config's `optimal` rule
    (`optimal_probes` gives either rule from the other fields).
    """

    explore_steps: jax.Array
    exploit_steps: jax.Array
    exploit_optimal_steps: jax.Array
    probe_steps: jax.Array
    probe_optimal_steps: jax.Array
    probe_unjittered_steps: jax.Array
    probe_goal: jax.Array
    probe_optimal: jax.Array


def probe_is_optimal(steps, goal, n_star, n_unjittered, rule: str):
    """Elementwise (numpy or jax): whether probes count as optimal under `rule` (OPTIMAL_RULES).

    "exact": goal & steps == n_star (n* of the jittered start, SPEC 5.2); "unjittered": goal &
    steps <= n_unjittered (n* of the unjittered probe start).
    """
    _check_choice("rule", rule, OPTIMAL_RULES)
    return goal & (steps == n_star if rule == "exact" else steps <= n_unjittered)


def optimal_probes(record: PairRecord, rule: str):
    """`probe_is_optimal` on a PairRecord's probe fields."""
    return probe_is_optimal(
        record.probe_steps,
        record.probe_goal,
        record.probe_optimal_steps,
        record.probe_unjittered_steps,
        rule,
    )


@dataclass(frozen=True)
class QLearningResult:
    """Host-side result of `run` for S seeds over P = n_trials / 2 trial pairs.

    seeds: [S] int; curves: PairRecord of numpy [S, P]; q: [S, cells*cells, 4] final tables;
    stability: [S] int32 trial index (explore + exploit, 0-based) opening the first streak of
    `STABILITY_WINDOW` optimal probes (the config's `optimal` rule), -1 if none; stabilised: [S]
    bool. `stability_under(rule, count)` scores the same curves under either rule, counted over
    explore + exploit trials (count="all", 2k + 1 for probe k, as `stability`) or over explore
    trials only (count="explore", k; `jaxlcs.metrics.STABILITY_COUNTS`).
    """

    seeds: np.ndarray
    curves: PairRecord
    q: np.ndarray
    stability: np.ndarray
    stabilised: np.ndarray

    def stability_under(self, rule: str, count: str = "all") -> tuple[np.ndarray, np.ndarray]:
        """(stability [S], stabilised [S]) with probes scored by `rule` (OPTIMAL_RULES), counted
        as `count` says ("all" or "explore", `jaxlcs.metrics.time_to_stability`)."""
        optimal = np.asarray(optimal_probes(self.curves, rule))
        return time_to_stability(optimal, STABILITY_WINDOW, count)


def grid_cells(step: float) -> int:
    """Host side: cells per axis, floor(1 / step) + 1 (21 at 0.05, 201 at 0.005; SPEC 6.1)."""
    return math.floor(1.0 / step + 1e-6) + 1


def cell_index(obs: jax.Array, step: float | jax.Array, cells: int) -> jax.Array:
    """Device side: flat cell of a perceived position obs [2] in [0, 1]^2, int32 scalar.

    eq. 5 as printed, floor(x~ * (1 / step)), clipped so that x~ = 1 falls in the last cell.
    """
    ij = jnp.clip(jnp.floor(obs * (1.0 / step)).astype(jnp.int32), 0, cells - 1)
    return ij[0] * cells + ij[1]


def _choose(
    key: jax.Array, q_row: jax.Array, explore, policy: str, ties: str, epsilon
) -> jax.Array:
    """One seed's action from q_row [4]: the explore policy if `explore` (bool []), else greedy.

    Greedy takes the argmax, ties broken to the first maximal action (ties="first") or uniformly
    at random (a uniform score per tied action). One uniform draw serves every choice, which keeps
    the compiled step small.
    """
    u = jax.random.uniform(key, (2 + N_ACTIONS,))
    if ties == "first":
        greedy = jnp.argmax(q_row)  # jnp.argmax returns the first maximal index
    else:
        greedy = jnp.argmax(jnp.where(q_row == q_row.max(), u[2:], -1.0))
    random_action = jnp.minimum((u[1] * N_ACTIONS).astype(jnp.int32), N_ACTIONS - 1)
    if policy == "uniform":
        other = random_action
    elif policy == "roulette":
        # SPEC 1.6: probability proportional to max(Q, 0), uniform when all are 0.
        w = jnp.maximum(q_row, 0.0)
        w = jnp.where(w.sum() > 0, w, 1.0)
        cdf = jnp.cumsum(w) / w.sum()
        other = jnp.minimum(jnp.sum(cdf <= u[1]), N_ACTIONS - 1)
    else:
        other = jnp.where(u[0] < epsilon, random_action, greedy)
    return jnp.where(explore, other, greedy)


def make_chunk(
    env, params, cfg: QLearningConfig, n_pairs: int
) -> Callable[[QState], tuple[QState, PairRecord]]:
    """Device side: a jitted function running `n_pairs` trial pairs for a batch of seeds.

    env, params: an `envs.make("gridworld...")` pair (reset, reset_probe, step; n* from
    `envs.gridworld.optimal_steps`).
    The returned function maps QState with leaves [S, ...] to (QState [S, ...], PairRecord [S, P]).
    Configurations that differ only in params, alpha, gamma, epsilon or probe_max_steps share one
    compiled kernel.
    """
    cells = grid_cells(float(params.step))
    kernel = _kernel(env, cells, n_pairs, cfg.policy, cfg.ties, cfg.exploit_learns, cfg.optimal)
    probe_params = params.replace(
        max_steps=params.max_steps if cfg.probe_max_steps is None else cfg.probe_max_steps
    )
    # alpha and gamma enter as divisions by their reciprocals, given per seed as data. XLA's CPU
    # backend contracts a*b + c into one FMA wherever it fuses the two, and what it fuses depends
    # on the batch shape, so plain products would move a seed's Q values by an ulp with its batch.
    # A division is never contracted, and a divisor that is per-seed data (not a constant or a
    # broadcast) is not rewritten into a product with its reciprocal.
    coef = np.array([1.0 / cfg.alpha, 1.0 / cfg.gamma, cfg.epsilon], np.float32)
    return lambda states: kernel(
        states, np.tile(coef, (states.q.shape[0], 1)), params, probe_params
    )


@cache
def _kernel(
    env, cells: int, n_pairs: int, policy: str, ties: str, exploit_learns: bool, optimal: str
) -> Callable:
    """The jitted chunk `(QState [S], coef [S, 3], params, probe_params) -> (QState, PairRecord)`.

    probe_params: `params` with the probes' cap as max_steps.

    One move is written for one seed and vmapped; the step loop runs over the whole batch until
    every seed's trial is done, and a finished seed's moves change nothing. (A while loop inside
    the vmap would instead re-select every seed's whole Q table on every move.) The three trials
    of a pair are one scan over the trial kind, so the trial loop is compiled once.
    """

    def move(coef, params, q, key, obs, state, active, steps, truncated, explore, learn):
        """One seed's move: coef [3] = (1/alpha, 1/gamma, epsilon), q [cells*cells, 4], obs [2]."""
        key, k_act, k_env = jax.random.split(key, 3)
        s = cell_index(obs, params.step, cells)
        action = _choose(k_act, q[s], explore, policy, ties, coef[2]).astype(jnp.int32)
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

    def trial(coef, params, probe_params, q, keys, kind):
        """One trial of `kind` for every seed: coef [S, 3], q [S, cells*cells, 4], keys [S]."""
        params = jax.tree.map(lambda p, b: jnp.where(kind == PROBE, b, p), params, probe_params)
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
        return q, (steps, n_star, ~truncated)

    def pair(coef, params, probe_params, qs: QState) -> tuple[QState, PairRecord]:
        keys = jax.vmap(partial(jax.random.split, num=1 + len(TRIAL_KINDS)))(qs.key)
        key, trial_keys = keys[:, 0], jnp.moveaxis(keys[:, 1:], 1, 0)
        q, (steps, n_star, goal) = jax.lax.scan(
            lambda q, x: trial(coef, params, probe_params, q, *x),
            qs.q,
            (trial_keys, jnp.array(TRIAL_KINDS)),
        )
        unjittered = optimal_steps(jnp.array(PROBE_START, jnp.float32), probe_params)
        unjittered = jnp.broadcast_to(unjittered, steps[PROBE].shape)
        record = PairRecord(
            explore_steps=steps[EXPLORE],
            exploit_steps=steps[EXPLOIT],
            exploit_optimal_steps=n_star[EXPLOIT],
            probe_steps=steps[PROBE],
            probe_optimal_steps=n_star[PROBE],
            probe_unjittered_steps=unjittered,
            probe_goal=goal[PROBE],
            probe_optimal=probe_is_optimal(
                steps[PROBE], goal[PROBE], n_star[PROBE], unjittered, optimal
            ),
        )
        return QState(q, key), record

    @jax.jit
    def chunk(qs: QState, coef: jax.Array, params, probe_params) -> tuple[QState, PairRecord]:
        qs, records = jax.lax.scan(
            lambda c, _: pair(coef, params, probe_params, c), qs, None, length=n_pairs
        )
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
    if cfg.probe_max_steps is not None:
        env.validate_params(params.replace(max_steps=cfg.probe_max_steps))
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
