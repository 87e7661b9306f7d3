"""What a saved population has learned: how general its conditions are and how its values compare
with the optimum (the diagnostics behind the README's account of the non-TCS plateau).

    python -m experiments.analysis.inspect_population results/grid_nxcsf-n1000-mu/snn-mu.final.ckpt
    python -m experiments.analysis.inspect_population <run>.ckpt --states 512 --out report.json
    python -m experiments.analysis.inspect_population --random mlp  # the covering distribution

For each seed of a checkpoint (`jaxlcs.runner.Run.save`, or a driver's `<name>.final.ckpt`):

- generality: the share of `--states` start states (the env's own random starts) on which each
  classifier matches, every network evaluated from fresh membranes as when an [M] forms at trial
  start (SPEC 2.7); quantiles over the macroclassifiers, and how much of the population's
  numerosity and fitness sits in classifiers matching at least 90% of the states;
- one-action classifiers: the share that advocate the same action wherever they match;
- experience: the median number of reinforcements per macroclassifier and the share never
  reinforced (under TCS most set members leave without an update, SPEC 4.7);
- who holds the fitness: the share of classifiers whose error is below eps0 (accurate, SPEC
  1.11), the Spearman rank correlation of experience with fitness per micro (over the reinforced
  ones), and per experience bin (0, 1-9, 10-49, 50+ updates) the share of the macroclassifiers,
  of the fitness and of the deletion votes (SPEC 1.16);
- under TCS, how the explore trials' action sets were dropped so far (the run's counters): the
  shares of drops by timeout, by no member matching, by the roulette and forced (SPEC 4.6-4.7);
- flicker: each state evaluated 6 times in a row with membranes carried from fresh (as a set in
  control under TCS evaluates them, SPEC 2.7), the share of consecutive evaluations in which a
  classifier's decoded action, and its match bit, change; 0 for the MLP, which has no state;
- with `--set-trials K` (alias `--parent-trials`), network size through the life of an action
  set over K explore trials (`set_profile`): the mean hidden-neuron count of the population, of
  each [A] as it forms, of the classifiers reinforced and of the parents the GA picks; the sets'
  sizes; under TCS, how often members leave a continuing set by not matching and by not
  advocating the re-selected action, and, step by step after formation, the re-selected
  action's share of the members against a headcount-proportional choice's and the stayers'
  size against the members' (selection on network size);
- one greedy trial from the probe start (else an exploit start) on a copy of the seed's state: its
  length, whether it reached the goal, and, where the env knows its optimum (`optimal_steps`,
  the grids) and the run is not TCS, max PA against the optimal value V* = r * gamma^(n* - 1)
  along the way (NaN otherwise: the TCS payoff discounts by eq. 7); and the gap
  between the best and the second-best action's PA. PA is computed as the XCS loop forms it
  (fitness-weighted over the matching classifiers, fresh membranes); under TCS the set in control
  picks the action, so the PA figures describe the population, not that choice.

`--random NET` profiles `--n-random` fresh random networks of NET (SPEC 2.8's covering
distribution, one hidden neuron unless `--hidden`) on the grid's states instead: how many match
everywhere, nowhere, or on 10-90% of the states, and the share of networks matching everywhere
among those covering keeps at a random state (it keeps one with probability = its generality).

Prints a table and writes the figures as JSON (default: beside the checkpoint).
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

import envs
from experiments.common import format_table, require_at_least, write_json
from jaxlcs import networks, tcs, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import random_networks
from jaxlcs.runner import Run

BROAD = 0.9  # a classifier matching at least this share of the sampled states counts as broad


def sample_states(run: Run, n_states: int, key: int = 0) -> jax.Array:
    """Observations of `n_states` random trial starts of the run's env, [K, I]."""
    return _starts(run.kernels.env, run.kernels.env_params, n_states, key)


def _starts(env, params, n_states: int, key: int) -> jax.Array:
    keys = jax.random.split(jax.random.PRNGKey(key), n_states)
    obs, _ = jax.vmap(lambda kk: env.reset(kk, params))(keys)
    return obs


def _match_all(net, alive, states, table, config) -> tuple[np.ndarray, np.ndarray]:
    def one(x):
        return xcsf.match_and_act(net, alive, x, table, config)

    match, act = jax.lax.map(one, states)
    return np.asarray(match), np.asarray(act)


REPEATS = 6  # evaluations of one input in a row with carried membranes (`flicker`)


EXPERIENCE_BINS = {"0": (0, 0), "1-9": (1, 9), "10-49": (10, 49), "50+": (50, np.inf)}


def fitness_holders(experience, num, fitness, error, votes, eps0_abs: float) -> dict:
    """Who holds the fitness (numpy arrays over the live macroclassifiers): the share with error
    below eps0_abs, the Spearman correlation of experience with fitness per micro over the
    reinforced ones (NaN with fewer than 3 or no variation), and per EXPERIENCE_BINS bin the
    share of macroclassifiers, of fitness and of deletion votes."""
    reinforced = experience > 0
    rho = float("nan")
    fpm = fitness / np.maximum(num, 1)
    if reinforced.sum() >= 3 and np.ptp(experience[reinforced]) > 0 and np.ptp(fpm[reinforced]) > 0:
        rho = float(stats.spearmanr(experience[reinforced], fpm[reinforced])[0])
    total_f, total_v, n = max(fitness.sum(), 1e-30), max(votes.sum(), 1e-30), max(len(num), 1)
    bins = {}
    for name, (lo, hi) in EXPERIENCE_BINS.items():
        m = (experience >= lo) & (experience <= hi)
        bins[name] = {
            "share": float(m.sum() / n),
            "fitness_share": float(fitness[m].sum() / total_f),
            "vote_share": float(votes[m].sum() / total_v),
        }
    return {
        "accurate_share": float(np.mean(error < eps0_abs)) if error.size else 0.0,
        "experience_fitness_spearman": rho,
        "by_experience": bins,
    }


DROPS = ("drop_timeout", "drop_none_match", "drop_roulette", "drop_forced")


def drop_shares(counters: dict, seed_index: int) -> dict:
    """The shares of a TCS run's explore drops so far by cause (`Run.counters`), {} if none."""
    counts = {k: int(np.asarray(counters[k])[seed_index]) for k in DROPS if k in counters}
    total = sum(counts.values())
    return {k.removeprefix("drop_"): v / total for k, v in counts.items()} if total else {}


@functools.cache
def _flicker(config: XCSFConfig, n_inputs: int, repeats: int = REPEATS):
    """Jitted: for networks `net` and states [K, I], each network's share of consecutive pairs
    among `repeats` evaluations of one input, membranes carried from fresh (SPEC 2.7 under TCS),
    in which its decoded action (through `table`) or its match bit changes; [K, C] each."""

    def one(net, table, x):
        mem0 = networks.initial_state(config.net, net.node_alive.shape[0], n_inputs, config)

        def body(mem, _):
            high, mem = networks.evaluate(config.net, net, x, mem, config)
            return mem, (table[networks.decode(high)], networks.matches(high))

        _, (act, match) = jax.lax.scan(body, mem0, None, length=repeats)
        return (act[1:] != act[:-1]).mean(axis=0), (match[1:] != match[:-1]).mean(axis=0)

    return jax.jit(lambda net, table, states: jax.lax.map(lambda x: one(net, table, x), states))


def random_profile(
    net: str, n: int = 4000, n_hidden: int = 1, n_states: int = 256, env_name: str = "gridworld"
) -> dict:
    """How often fresh random networks (SPEC 2.8) match everywhere, nowhere or in between on
    `n_states` random starts of `env_name`."""
    env, params = envs.make(env_name)
    config = XCSFConfig(net=net, max_hidden=max(n_hidden, 1))
    nets, _ = random_networks(jax.random.PRNGKey(1), n, config, env.obs_size, n_hidden=n_hidden)
    states = _starts(env, params, n_states, 0)
    match, _ = _match_all(nets, jnp.ones(n, bool), states, xcsf.decode_table(env_name), config)
    g = match.mean(axis=0)
    return {
        "net": net,
        "n_networks": n,
        "n_hidden": n_hidden,
        "everywhere": float(np.mean(g == 1)),
        "nowhere": float(np.mean(g == 0)),
        "specific": float(np.mean((g > 0.1) & (g < 0.9))),
        # Covering at a random state keeps a network with probability equal to its generality.
        "everywhere_among_covered": float(np.sum(g == 1) / max(np.sum(g), 1e-30)),
    }


def match_profile(run: Run, seed_index: int, states: jax.Array) -> dict:
    """Generality and action consistency of one seed's live classifiers on `states` [K, I]."""
    pop = jax.tree.map(lambda a: a[seed_index], run.state.pop)
    match, act = _match_all(pop.net, pop.alive, states, run.kernels.table, run.config)
    flicker = _flicker(run.config, states.shape[-1])(pop.net, run.kernels.table, states)
    flicker_act, flicker_match = (np.asarray(f) for f in flicker)
    alive = np.asarray(pop.alive)
    match, act = match[:, alive], act[:, alive]
    num = np.asarray(pop.num)[alive]
    fitness = np.asarray(pop.fitness)[alive]
    experience = np.asarray(pop.exp)[alive]
    error = np.asarray(pop.error)[alive]
    votes = np.asarray(xcsf.deletion_votes(pop, run.config))[alive]
    generality = match.mean(axis=0)
    n_actions = run.kernels.n_actions
    counts = np.stack([(match & (act == a)).sum(axis=0) for a in range(n_actions)])
    matched = match.sum(axis=0)
    one_action = (matched > 0) & (counts.max(axis=0) == matched)
    broad = generality >= BROAD
    return {
        "macroclassifiers": int(alive.sum()),
        "microclassifiers": int(num.sum()),
        "generality": generality,
        "generality_quantiles": {
            str(q): float(np.quantile(generality, q)) for q in (0.1, 0.25, 0.5, 0.75, 0.9)
        },
        "broad_share": float(broad.mean()),
        "broad_numerosity_share": float(num[broad].sum() / max(num.sum(), 1)),
        "broad_fitness_share": float(fitness[broad].sum() / max(fitness.sum(), 1e-30)),
        "never_matching_share": float((matched == 0).mean()),
        "one_action_share": float(one_action[matched > 0].mean()) if np.any(matched) else 0.0,
        "match_set_size": float(match.sum(axis=1).mean()),
        # How much of the population has been reinforced at all (under TCS many never are).
        "experience_median": float(np.median(experience)) if experience.size else 0.0,
        "never_reinforced_share": float(np.mean(experience == 0)) if experience.size else 0.0,
        **fitness_holders(experience, num, fitness, error, votes, run.config.eps0_abs),
        # The same input evaluated REPEATS times with carried membranes: how often the advocated
        # action and the match bit change (0 for the MLP, which has no state).
        "action_flicker": float(flicker_act[:, alive].mean()),
        "match_flicker": float(flicker_match[:, alive].mean()),
    }


@functools.cache
def _look(k: xcsf.Kernels, has_opt: bool):
    """Jitted, for one seed's state: max PA as the XCS loop forms it, the gap to the second-best
    action's PA, and the optimal moves n* from the true position (-1 without `has_opt`)."""

    @jax.jit
    def look(s):
        pop = s.pop
        match, act = xcsf.match_and_act(pop.net, pop.alive, s.obs, k.table, k.config)
        p = xcsf.predict(pop.pred_w, s.obs, k.config.x0)
        pa, present = xcsf.prediction_array(p, pop.fitness, match, act, k.n_actions)
        ranked = jnp.sort(jnp.where(present, pa, -jnp.inf))[::-1]
        gap = jnp.where(jnp.sum(present) > 1, ranked[0] - ranked[1], jnp.nan)
        n_opt = k.env.optimal_steps(s.env_state.pos, k.env_params) if has_opt else -1
        return ranked[0], gap, n_opt

    return look


@functools.cache
def _greedy_record(k: xcsf.Kernels, has_opt: bool):
    """`Run.play`'s record for `greedy_values`: the observation and `_look` before each step,
    and whether the step reached the goal (one function per kernels, so it compiles once)."""
    look = _look(k, has_opt)

    def record(before, after, out):
        max_pa, gap, n_opt = look(before)
        return {"obs": before.obs, "max_pa": max_pa, "gap": gap, "n_opt": n_opt, "goal": out.goal}

    return record


def greedy_values(run: Run, seed_index: int = 0, key: int = 0) -> dict:
    """One greedy trial (probe start if the run has probes, else exploit) of a copy of a seed's
    state, in one device call (`Run.play`): per step the observation, max PA, the PA gap between
    the two best actions and, where the env has `optimal_steps` (and the run is not TCS),
    V* = r * gamma^(n* - 1) at the true position."""
    k, cfg = run.kernels, run.config
    mode = xcsf.PROBE if k.probes else xcsf.EXPLOIT
    # V* is the XCS loop's discounted value; the TCS payoff (eq. 7) discounts otherwise.
    has_opt = hasattr(k.env, "optimal_steps") and not cfg.tcs
    reward = float(getattr(k.env_params, "reward", 1000.0))
    trial = run.play(_greedy_record(k, has_opt), seed_index, key, mode)
    max_pa = trial["max_pa"].astype(np.float64)
    n_opt = trial["n_opt"].astype(np.int64)
    # Python's float power, as before the device loop (numpy's differs in the last bit).
    v_star = np.array([reward * cfg.gamma ** (int(n) - 1) if has_opt else np.nan for n in n_opt])
    return {
        "mode": "probe" if mode == xcsf.PROBE else "exploit",
        "steps": len(max_pa),
        "goal": bool(trial["goal"][-1]),
        "observations": trial["obs"].tolist(),
        "max_pa": max_pa,
        "pa_gap": trial["gap"].astype(np.float64),
        "v_star": v_star,
        "pa_over_v_star": float(np.mean(max_pa / v_star)) if has_opt else float("nan"),
    }


def set_profile(run: Run, seed_index: int = 0, n_trials: int = 10, key: int = 500) -> dict:
    """Network size through the life of an action set, and the GA's parents (SPEC 1.13, §4).

    Plays `n_trials` explore trials on copies of the seed's state, each in one device call
    (`Run.play` with `_set_record`, which sums what is needed on device), and reports the
    numerosity-weighted mean hidden-neuron count of: the population; each [A] as it forms (after
    covering); the classifiers reinforced (those whose experience rose in a step: the dropped [D]
    and the set at the goal under TCS, [A]-1 and the final [A] without); and the parents each GA
    event picks (`StepOut.parents`, looked up in the state after the step). Also the mean
    macroclassifiers per formed set and per reinforcing step, and, under TCS, why members leave a
    continuing set: not matching (SPEC 4.6), or matching but not advocating the re-selected
    action (SPEC 4.8), each as a share of member-steps. `ga_sets`: the GA events by the size of
    the set they fired on (1, 2-3, 4+ macroclassifiers) and those sets' mean hidden neurons
    (steps that reinforced two sets are left out). The GA draws one pair per set however large
    (SPEC 1.13), so the members of small sets reproduce most per head. Under TCS, each set is
    also followed from formation to its end (`_SetLives.report`): how many end with one member,
    those sets' mean hidden neurons at formation against their survivor's, and step by step
    after formation how the members' mean hidden shifts and how many are left. The kernels
    refresh the sets' GA time stamps as in the run, but the host GA does not run on the copies:
    no offspring are inserted and nobody is deleted. NaN where nothing was seen."""
    pop = run.state.pop
    hidden = np.asarray(pop.net.node_alive[seed_index]).sum(axis=-1)
    num, alive = np.asarray(pop.num[seed_index]), np.asarray(pop.alive[seed_index])
    population = _Tally()
    population.add(_sums(hidden, num, alive, np))
    formed, reinforced, parents = _Tally(), _Tally(), []
    ga_sets = {b: _Tally() for b in GA_SET_BINS}
    leave = {"member_steps": 0, "no_match": 0, "action": 0, "choices": []}
    lives = _SetLives()
    is_tcs = run.config.tcs
    record = _set_record(run.kernels)
    for k in range(n_trials):
        rows = run.play(record, seed_index, key=key + k, mode=xcsf.EXPLORE)
        for t in range(len(rows["done"])):
            r = {name: v[t] for name, v in rows.items()}
            fired = np.flatnonzero(r["ga"])
            parents.extend(r["parent_hidden"][fired].ravel().tolist())
            reinforced.add(r["reinforced"])
            if fired.size == 1 and _one_set_reinforced(
                is_tcs, r["goal"], r["chain"], r["reason"], r["has_prev"]
            ):
                ga_sets[_size_bin(int(r["reinforced"][2]))].add(r["reinforced"])
            done, is_formation = bool(r["done"]), bool(r["formation"])
            age = lives.age
            if is_tcs:
                lives.step(int(r["life"][0]), int(r["life"][1]), is_formation, done)
            if done:
                continue  # the state after is the next trial's start
            if is_formation:
                formed.add(r["formed"])
            if is_tcs and bool(r["chain"]) and int(r["reason"]) in tcs.CONTINUES:
                _add_leavers(leave, r["leavers"], age, int(r["action"]))
    steps = leave["member_steps"]
    return {
        "trials": n_trials,
        "population_hidden": population.mean(),
        "formed_hidden": formed.mean(),
        "reinforced_hidden": reinforced.mean(),
        "parent_hidden": float(np.mean(parents)) if parents else float("nan"),
        "parents": len(parents),
        "formed_set_size": formed.set_size(),
        "reinforced_set_size": reinforced.set_size(),
        "leave_no_match": leave["no_match"] / steps if steps else float("nan"),
        "leave_action": leave["action"] / steps if steps else float("nan"),
        "ga_sets": {b: {"events": t.sets, "hidden": t.mean()} for b, t in ga_sets.items()},
        "reselection_by_step": _reselections(leave["choices"], LIFE_STEPS),
        **lives.report(),
    }


def _sums(hidden, num, rows, xp=jnp):
    """What `_Tally.add` takes for the classifiers in `rows`: (sum of hidden * numerosity, sum of
    numerosity, how many), integers (int32 on device: at most max_hidden * N)."""
    r = rows.astype(xp.int32)
    return xp.stack([xp.sum(hidden * num * r), xp.sum(num * r), xp.sum(r)])


@functools.cache
def _set_record(k: xcsf.Kernels):
    """`Run.play`'s record for `set_profile`: per step, the sums its tallies need (one function
    per kernels, so it compiles once). Hidden counts are of the state after the step, where
    covering has inserted its classifiers and `out.parents` points."""
    cfg = k.config
    continues = jnp.asarray(sorted(tcs.CONTINUES), jnp.int32)

    def record(before, after, out):
        pop = after.pop
        h = pop.net.node_alive.sum(axis=-1).astype(jnp.int32)
        num = pop.num.astype(jnp.int32)
        rose = (pop.exp > before.pop.exp) & before.pop.alive
        row = {
            "done": out.done,
            "goal": out.goal,
            "ga": out.ga,
            "parent_hidden": h[out.parents],
            "reinforced": _sums(h, num, rose),
            "formed": _sums(h, num, after.aset if cfg.tcs else after.prev_mask),
            "formation": out.formations > before.formations,
            "life": jnp.stack([jnp.sum(after.aset), jnp.sum(h * after.aset)]).astype(jnp.int32),
            "chain": before.chain,
            "reason": out.reason,
            "has_prev": before.has_prev,
            "action": after.action,
        }
        if cfg.tcs:
            need = before.chain & ~out.done & jnp.any(out.reason == continues)
            args = (before.aset, before.pop, before.obs, k.evaluation_mem(before))
            row["leavers"] = jax.lax.cond(
                need,
                lambda: _leaver_sums(k, *args, after.aset, after.action),
                lambda: jnp.zeros(LEAVER_SUMS + k.n_actions, jnp.int32),
            )
        return row

    return record


def _reselections(choices: list[tuple], steps: int) -> list[dict]:
    """`_add_leavers`' re-selection records averaged by steps since formation, 1 to steps - 1:
    how many, the re-selected action's mean share of the members, the mean share a
    headcount-proportional choice would give, and the mean hidden shift of the stayers."""
    rows = np.array(choices, float).reshape(-1, 4)
    out = []
    for age in range(1, steps):
        at = rows[rows[:, 0] == age, 1:]
        means = at.mean(axis=0) if len(at) else np.full(3, np.nan)
        out.append(
            {
                "steps": len(at),
                "chosen_share": float(means[0]),
                "proportional_share": float(means[1]),
                "hidden_shift": float(means[2]),
            }
        )
    return out


LIFE_STEPS = 8  # steps after formation over which `_SetLives` reports a set's shrinking


class _SetLives:
    """TCS sets followed from formation to their end (the next [M] or the trial's end): after
    each step, the number of members and their mean hidden neurons (plain means over macros)."""

    def __init__(self, steps: int = LIFE_STEPS):
        self.steps = steps
        self.lives: list[list[tuple[int, float]]] = []
        self.current = None

    @property
    def age(self) -> int:
        """Steps since the set being followed formed (0 when none is)."""
        return 0 if self.current is None else len(self.current)

    def step(self, members: int, hidden: int, is_formation: bool, done: bool) -> None:
        """One step: the set's members after it and the sum of their hidden neurons."""
        if self.current is not None and (is_formation or done):
            self.lives.append(self.current)
            self.current = None
        if done or members == 0 or (self.current is None and not is_formation):
            return
        if is_formation:
            self.current = []
        self.current.append((members, hidden / members))

    def report(self) -> dict:
        """Sets followed; those ending with one member, with their mean hidden at formation and
        their survivor's; and, k steps after formation (k < steps), the mean over sets of the
        members' mean hidden minus the set's at formation, and the median members."""
        alone = [life for life in self.lives if life[-1][0] == 1]
        nan = float("nan")
        shift = np.full((len(self.lives), self.steps), np.nan)
        members = np.full((len(self.lives), self.steps), np.nan)
        for j, life in enumerate(self.lives):
            for k, (n, h) in enumerate(life[: self.steps]):
                shift[j, k], members[j, k] = h - life[0][1], n
        seen = ~np.isnan(shift).all(axis=0)
        return {
            "sets_followed": len(self.lives),
            "sets_ending_alone": len(alone),
            "alone_formed_hidden": float(np.mean([li[0][1] for li in alone])) if alone else nan,
            "alone_survivor_hidden": float(np.mean([li[-1][1] for li in alone])) if alone else nan,
            "hidden_shift_by_step": [
                float(np.nanmean(shift[:, k])) if seen[k] else nan for k in range(self.steps)
            ],
            "members_by_step": [
                float(np.nanmedian(members[:, k])) if seen[k] else nan for k in range(self.steps)
            ],
        }


GA_SET_BINS = ("1", "2-3", "4+")  # members of the set a GA event fires on


def _size_bin(members: int) -> str:
    return "1" if members == 1 else "2-3" if members <= 3 else "4+"


def _one_set_reinforced(is_tcs: bool, goal, chain, reason, has_prev) -> bool:
    """Whether the step reinforced one set only, so that the classifiers whose experience rose
    are the set the GA fired on. Two are reinforced at the goal after a drop under TCS (the
    dropped [D] and the new set), and at the goal after a first step without TCS ([A]-1, [A])."""
    if not bool(goal):
        return True
    if is_tcs:
        return not (bool(chain) and int(reason) not in tcs.CONTINUES)
    return not bool(has_prev)


class _Tally:
    """Numerosity-weighted hidden-neuron sums over sets of classifiers, and the sets' sizes."""

    def __init__(self):
        self.weighted = self.num = 0.0
        self.sets = self.members = 0

    def add(self, sums) -> None:
        """One set, from `_sums` (weighted, num, members): nothing when it has no members."""
        weighted, num, members = (int(v) for v in sums)
        if members:
            self.weighted += float(weighted)
            self.num += float(num)
            self.sets += 1
            self.members += members

    def mean(self) -> float:
        return self.weighted / self.num if self.num else float("nan")

    def set_size(self) -> float:
        return self.members / self.sets if self.sets else float("nan")


LEAVER_SUMS = 7  # _leaver_sums' counts before its per-action ones


def _leaver_sums(k: xcsf.Kernels, aset, pop, obs, mem, next_aset, next_action) -> jax.Array:
    """Device side, for a continuing TCS step: [member-steps, leavers not matching, leavers not
    advocating the re-selected action, matching members, their hidden sum, stayers, their hidden
    sum, then the matching members advocating each env action]. Networks are evaluated from the
    membranes the step used (`Kernels.evaluation_mem`), actions decoded as the step decodes them
    (`Kernels.table`)."""
    cfg = k.config
    members = aset & pop.alive
    high, _ = networks.evaluate(cfg.net, pop.net, obs, mem, cfg)
    match = networks.matches(high)
    left = members & match
    act = k.table[networks.decode(high)]
    stays = left & (act == next_action)
    h = pop.net.node_alive.sum(axis=-1).astype(jnp.int32)
    sums = [
        jnp.sum(members),
        jnp.sum(members & ~match),
        jnp.sum(left & ~next_aset),
        jnp.sum(left),
        jnp.sum(h * left),
        jnp.sum(stays),
        jnp.sum(h * stays),
    ]
    per_action = [jnp.sum(left & (act == a)) for a in range(k.n_actions)]
    return jnp.stack(sums + per_action).astype(jnp.int32)


def _add_leavers(leave: dict, sums: np.ndarray, age: int, action: int) -> None:
    """A continuing TCS step's member-steps and leavers (`_leaver_sums`): not matching, or not
    advocating the re-selected action `action`.

    Where the matching members advocate more than one action, the re-selection (SPEC 4.8) is
    also recorded in ``leave["choices"]`` as (`age`: steps since the set formed, the re-selected
    action's share of the matching members, the sum of their actions' squared shares, and the
    mean hidden neurons of those who stay minus the matching members'), all over
    macroclassifiers. The squared shares sum to the mean share a choice proportional to
    headcount would pick, and such a choice would leave the mean hidden unchanged on average."""
    sums = [int(v) for v in sums]
    leave["member_steps"] += sums[0]
    leave["no_match"] += sums[1]
    leave["action"] += sums[2]
    n_left, h_left, n_stays, h_stays = sums[3:LEAVER_SUMS]
    counts = np.array(sums[LEAVER_SUMS:], np.int64)
    present = np.flatnonzero(counts)
    if present.size > 1 and n_stays:
        share = counts[: present[-1] + 1] / n_left  # as np.bincount of the actions would give
        shift = h_stays / n_stays - h_left / n_left
        leave["choices"].append((age, float(share[action]), float(share @ share), shift))


def inspect(run: Run, n_states: int = 256) -> list[dict]:
    """`match_profile` and `greedy_values` of every seed of a run."""
    states = sample_states(run, n_states)
    out = []
    for i, seed in enumerate(run.seeds):
        trial = greedy_values(run, i)
        drops = drop_shares(run.counters, i) if run.config.tcs else {}
        out.append(
            {"seed": seed, **match_profile(run, i, states), "greedy_trial": trial, "drops": drops}
        )
    return out


def _row(r: dict) -> list[str]:
    t = r["greedy_trial"]
    q = r["generality_quantiles"]
    return [
        str(r["seed"]),
        str(r["macroclassifiers"]),
        f"{q['0.25']:.2f} / {q['0.5']:.2f} / {q['0.75']:.2f}",
        f"{100 * r['broad_share']:.0f}% ({100 * r['broad_numerosity_share']:.0f}%, "
        f"{100 * r['broad_fitness_share']:.0f}%)",
        f"{100 * r['one_action_share']:.0f}%",
        f"{r['match_set_size']:.0f}",
        f"{r['experience_median']:.0f} ({100 * r['never_reinforced_share']:.0f}%)",
        f"{r['action_flicker']:.2f} / {r['match_flicker']:.2f}",
        f"{t['steps']} ({'goal' if t['goal'] else 'cap'})",
        f"{t['pa_over_v_star']:.2f}",
        f"{np.nanmedian(t['pa_gap']):.1f}",
    ]


def _print_holders(r: dict, eps0_abs: float) -> None:
    """The lines `main` prints for one seed's fitness holders and, under TCS, drops."""
    bins = ", ".join(
        f"{name}: {100 * b['share']:.1f}% / {100 * b['fitness_share']:.1f}% / "
        f"{100 * b['vote_share']:.1f}%"
        for name, b in r["by_experience"].items()
    )
    print(
        f"seed {r['seed']}: accurate (error < {eps0_abs:g}) {100 * r['accurate_share']:.1f}%, "
        f"Spearman(experience, F/num) {r['experience_fitness_spearman']:+.2f}; "
        f"by updates, share of classifiers / fitness / deletion votes: {bins}"
    )
    if r["drops"]:
        drops = ", ".join(f"{k} {100 * v:.1f}%" for k, v in r["drops"].items())
        print(f"  explore action sets dropped by: {drops}")


def _print_sets(seed: int, n_trials: int, sp: dict, tcs_run: bool) -> None:
    """The lines `main` prints for one seed's `set_profile`."""
    print(
        f"seed {seed} over {n_trials} explore trials, mean hidden neurons: "
        f"population {sp['population_hidden']:.2f}, [A] formed {sp['formed_hidden']:.2f} "
        f"({sp['formed_set_size']:.1f} macro), reinforced {sp['reinforced_hidden']:.2f} "
        f"({sp['reinforced_set_size']:.2f} macro per step), GA parents "
        f"{sp['parent_hidden']:.2f} ({sp['parents']})"
    )
    bins = ", ".join(
        f"{b} members: {v['events']} events, {v['hidden']:.2f}" for b, v in sp["ga_sets"].items()
    )
    print(f"  sets the GA fired on, by size: {bins}")
    if tcs_run:
        print(
            f"  sets ending with one member: {sp['sets_ending_alone']} of "
            f"{sp['sets_followed']}, formed with {sp['alone_formed_hidden']:.2f} hidden "
            f"neurons on average, survivor {sp['alone_survivor_hidden']:.2f}"
        )
        shift = " ".join(f"{v:+.2f}" for v in sp["hidden_shift_by_step"])
        left = " ".join(f"{v:.0f}" for v in sp["members_by_step"])
        print(f"  k steps after formation: members' hidden shift {shift}; median members {left}")
        print(
            f"  leaving a continuing set per member-step: not matching "
            f"{sp['leave_no_match']:.3f}, not advocating the action {sp['leave_action']:.3f}"
        )
        sel = sp["reselection_by_step"]
        print(
            "  re-selection among several actions, k = 1.. steps after formation (steps seen "
            + " ".join(str(r["steps"]) for r in sel)
            + "): the chosen action's share of the members "
            + " ".join(f"{r['chosen_share']:.2f}" for r in sel)
            + ", headcount-proportional "
            + " ".join(f"{r['proportional_share']:.2f}" for r in sel)
            + "; stayers' hidden shift "
            + " ".join(f"{r['hidden_shift']:+.2f}" for r in sel)
        )


def main(argv: list[str] | None = None) -> list[dict] | dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("checkpoint", type=Path, nargs="?", help="a Run checkpoint (.ckpt)")
    ap.add_argument("--random", choices=["mlp", "snn"], help="profile random networks instead")
    ap.add_argument("--n-random", type=int, default=4000, help="random networks (--random)")
    ap.add_argument("--hidden", type=int, default=1, help="their hidden neurons (--random)")
    ap.add_argument("--states", type=int, default=256, help="random start states to match on")
    ap.add_argument(
        "--set-trials",
        "--parent-trials",
        type=int,
        default=0,
        dest="set_trials",
        help="explore trials per seed following network size through action sets to the GA's "
        "parents (set_profile; 0: skip)",
    )
    ap.add_argument("--out", type=Path, help="JSON report (default: <checkpoint>.inspect.json)")
    args = ap.parse_args(argv)
    require_at_least("--states", args.states, 1)
    require_at_least("--set-trials", args.set_trials, 0)
    if args.random:
        if args.n_random < 1 or args.hidden < 1:
            raise ValueError("--n-random and --hidden must be >= 1")
        prof = random_profile(args.random, args.n_random, args.hidden, args.states)
        print(
            format_table(
                list(prof),
                [[f"{v:.3f}" if isinstance(v, float) else str(v) for v in prof.values()]],
            )
        )
        if args.out:
            write_json(args.out, prof)
        return prof
    if args.checkpoint is None or not args.checkpoint.is_file():
        raise ValueError(f"checkpoint {args.checkpoint} does not exist (or pass --random NET)")
    run = Run.load(args.checkpoint)
    report = inspect(run, args.states)
    header = [
        "seed",
        "macro",
        "generality q25/50/75",
        f"broad >= {BROAD:.0%} (num, F)",
        "one-action",
        "|[M]|",
        "exp median (exp 0)",
        "flicker: action / match",
        "greedy trial",
        "max PA / V*",
        "PA gap",
    ]
    print(f"{args.checkpoint}: {run.env_name}, {run.config.net}, N = {run.config.N}")
    print(format_table(header, [_row(r) for r in report]))
    for r in report:
        _print_holders(r, run.config.eps0_abs)
    for i, r in enumerate(report if args.set_trials else []):
        r["sets"] = set_profile(run, i, args.set_trials)
        _print_sets(r["seed"], args.set_trials, r["sets"], run.config.tcs)
    out = args.out or args.checkpoint.with_suffix(".inspect.json")
    write_json(out, {"checkpoint": str(args.checkpoint), "n_states": args.states, "seeds": report})
    print(f"report: {out}")
    return report


if __name__ == "__main__":
    main(sys.argv[1:])
