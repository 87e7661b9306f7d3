"""Benchmark of the whole N-XCSF engine on the grid world, next to the `xcsf` package.

    python -m experiments.bench.engine --quick   # three engine configurations, a few minutes
    python -m experiments.bench.engine           # all twelve, about a quarter of an hour

What it measures, all in one run on this machine:

1. Env steps per second (env steps x seeds / wall seconds) of `Run.advance` in a loop (the loop
   of `Run.run`: device calls of steps that end at a trial end or a GA event) on the grid
   world, SNN and MLP, N in {2000, 20000}, S in {1, 4, 16} seeds (--quick: three SNN ones).
2. Where that time goes. `_advance` (the step kernel), `_gather`, `_insert`, `_insert_at`, `_stats`
   and `_run_ga` of each `Run` are wrapped by timers that block on their results, and
   `Run.advance` itself is called unchanged: host share = (total - step kernel) / total; the
   remainder is split into the GA's small kernels (gather; insert, for all seeds at once or, when
   fewer than half of them have events, per seed with events), its host work (`ga.mutate` and
   the loop around it, numpy) and the rest (transfers, bookkeeping). Blocking on the insert
   kernel costs nothing extra: the next step waits for its result anyway. GA events come in
   bursts and only in explore trials, so the few steps timed of a large case may hold none: the
   host share is also given at the GA rate of the longest-timed one-seed case (see
   `EngineCase.summary`), and the target is judged on the larger.
3. One 5-step LIF rollout of N = 20000 classifiers (`networks.evaluate`, jitted, max_hidden 16,
   3 hidden neurons alive), beside the floor of reading its weights and link mask once, and the
   rollouts inside the engine's SNN step kernels (N = 2000 for 1 and 16 seeds).
4. Peak memory per seed: a subprocess per S in {1, 4} builds an SNN `Run` at N = 20000,
   max_hidden 16, and steps it; (VmHWM - VmRSS after imports) / S, the same for the resident set
   at the end, and the split of the peak into a fixed part and a part per seed.
5. The `xcsf` package (`pip install xcsf`) with one thread in multistep RL mode with neural rules
   (condition "rule_neural": one network per classifier whose outputs give match and action, as in
   N-XCSF; linear NLMS predictions) on a numpy copy of the grid world, at the same N.

Steady state. Covering fills an empty population at about one classifier per 20 steps, so reaching
N = 2000 would take ~40000 steps per configuration. Every population therefore starts full:
N random networks as covering draws them (numerosity 1), the analogue of xcsf's `pop_init`, with
GA time stamps at -theta_GA so that the first GA event comes at once. Warm-up (engine): the first
step (compilation), then steps until two GA calls (the first compiles the gather and insert
kernels) and at least `warmup_steps` steps. Warm-up (xcsf): `warmup_trials` trials. The engine runs
without probe trials, so both learners alternate explore and exploit trials (cap 200 moves).

Timing: rounds; in each round every case runs one block (engine: steps for at least `block_s`
seconds; xcsf: one explore + one exploit trial), so that load from other processes hits all cases
alike. Figures are medians over rounds, ratios the median of the per-round ratios. Results go to
results/bench_engine/ with the machine, the load average and the command.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import format_table, machine_info, write_json
from jaxlcs import native, networks, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import random_networks
from jaxlcs.runner import Run

ENV = "gridworld"
OUT_DIR = Path("results/bench_engine")
MAX_HIDDEN = 16
ROLLOUT_HIDDEN = 3  # alive hidden neurons of the rollout population ("a few", SPEC 2.8 starts at 1)
XCSF_INSTALL = "pip install xcsf  (or pip install -e '.[xcsf]')"

PROFILES = {
    "quick": {
        "engine": [("snn", 2000, 1), ("snn", 2000, 16), ("snn", 20000, 1)],
        "xcsf_sizes": [2000],
        "rollouts": [(20000, 1), (2000, 1), (2000, 16)],  # (N, S)
        "memory": {"N": 20000, "seeds": [1, 4], "steps": 30},
        "rounds": 3,
        "block_s": 1.0,
        "warmup_steps": 10,
        "warmup_trials": 4,
    },
    "full": {
        "engine": [(k, n, s) for k in ("snn", "mlp") for n in (2000, 20000) for s in (1, 4, 16)],
        "xcsf_sizes": [2000, 20000],
        "rollouts": [(20000, 1), (2000, 1), (2000, 16)],
        "memory": {"N": 20000, "seeds": [1, 4], "steps": 200},
        "rounds": 4,
        "block_s": 1.5,
        "warmup_steps": 10,
        "warmup_trials": 2,
    },
}
TARGETS = {
    "snn16_vs_xcsf": 4.0,  # 16 seeds of N = 2000 SNN together vs one xcsf run, env steps/s
    "snn1_vs_xcsf": 0.5,  # one seed vs one xcsf run
    "rollout_ms": 2.0,  # one 5-step LIF rollout of N = 20000
    "host_share": 0.30,  # at N = 20000
    "memory_mb_per_seed": 100.0,  # at N = 20000, max_hidden 16
}


def engine_config(net: str, n: int) -> XCSFConfig:
    return XCSFConfig(net=net, N=n, max_hidden=MAX_HIDDEN)


# ------------------------------------------------------------------------------- the engine


class Timed:
    """Host side: a callable that blocks on its wrapped callable's result and keeps the wall time
    of every call since the last `take`."""

    def __init__(self, fn: Callable) -> None:
        self.fn = fn
        self.times: list[float] = []

    def __call__(self, *args):
        start = time.perf_counter()
        out = jax.block_until_ready(self.fn(*args))
        self.times.append(time.perf_counter() - start)
        return out

    def take(self) -> list[float]:
        times, self.times = self.times, []
        return times


TIMED = ("_advance", "_gather", "_insert", "_insert_at", "_stats", "_run_ga")
GA_KERNELS = ("_gather", "_insert", "_insert_at")  # gather the parents, insert the offspring


def prefill(run: Run, key: jax.Array) -> None:
    """Host side: give every seed N random classifiers as covering draws its candidates (num 1,
    exp 0, the config's initial error and fitness) and GA stamps ts = -theta_GA, in slots 0..N-1."""
    cfg = run.config
    n, n_seeds = cfg.N, len(run.seeds)
    nets, rates = jax.vmap(lambda k: random_networks(k, n, cfg, run.n_inputs))(
        jax.random.split(key, n_seeds)
    )
    pop = run.state.pop

    def put(a: jax.Array, v) -> jax.Array:
        return a.at[:, :n].set(v)

    pop = pop.replace(
        net=jax.tree.map(put, pop.net, nets),
        rates=put(pop.rates, rates),
        error=put(pop.error, cfg.error_init),
        fitness=put(pop.fitness, cfg.fitness_init),
        as_size=put(pop.as_size, 1.0),
        ts=put(pop.ts, -cfg.theta_ga),
        num=put(pop.num, 1),
        alive=put(pop.alive, True),
    )
    # Replacing the networks dropped the evaluation cache (where the config has one): rebuild.
    pop = jax.jit(jax.vmap(lambda p: xcsf.with_cache(p, cfg, run.n_inputs)))(pop)
    run.state = run.state.replace(pop=pop)


class EngineCase:
    """Host side: one `Run` (S seeds of one config) stepped in timed blocks."""

    def __init__(self, net: str, n: int, n_seeds: int, devices: int = 1) -> None:
        self.net, self.n, self.n_seeds, self.devices = net, n, n_seeds, devices
        self.name = f"jaxlcs {net} N={n} S={n_seeds}" + (f" on {devices} devices" * (devices > 1))
        self.run = Run(
            ENV,
            engine_config(net, n),
            seeds=list(range(n_seeds)),
            n_trials=2**40,  # never finishes: a finished seed would stop running its GA
            probes=False,
            devices=devices,
        )
        prefill(self.run, jax.random.PRNGKey(12345))
        self.timers = {name: Timed(getattr(self.run, name)) for name in TIMED}
        for name, timer in self.timers.items():
            setattr(self.run, name, timer)
        self.blocks: list[dict] = []
        self.ga_call_s: list[float] = []  # every GA call after the first (which compiles)

    def warm_up(self, min_steps: int) -> dict:
        """The first step (compilation), then steps until at least two GA calls (the first
        compiles gather and insert, the others time the GA) and `min_steps` steps."""
        start = time.perf_counter()
        self.run.step()
        compile_s = time.perf_counter() - start
        while self.run.steps_taken < min_steps or len(self.timers["_run_ga"].times) < 2:
            self.run.advance()
        steps = self.run.steps_taken
        self.run._stats(self.run.state.pop)  # compiled here, not in a timed block
        self.ga_call_s = self.timers["_run_ga"].times[1:]
        for t in self.timers.values():
            t.take()
        return {"compile_s": compile_s, "steps": steps, "s": time.perf_counter() - start}

    def block(self, seconds: float) -> None:
        """Advance for at least `seconds` (and 2 calls); record where the time went."""
        ga0 = int(self.run.counters["ga_events"].sum())
        steps0, calls = self.run.steps_taken, 0
        cpu0, start = time.process_time(), time.perf_counter()
        while calls < 2 or time.perf_counter() - start < seconds:
            self.run.advance()
            calls += 1
        wall = time.perf_counter() - start
        steps = self.run.steps_taken - steps0
        t = {name: timer.take() for name, timer in self.timers.items()}
        self.ga_call_s += t["_run_ga"]
        self.blocks.append(
            {
                "steps": steps,
                "calls": calls,
                "env_steps": steps * self.n_seeds,
                "wall_s": wall,
                "cpu_s": time.process_time() - cpu0,
                "step_kernel_s": sum(t["_advance"]),
                "gather_insert_s": sum(sum(t[k]) for k in GA_KERNELS),
                "ga_host_s": sum(t["_run_ga"]) - sum(sum(t[k]) for k in GA_KERNELS),
                "stats_s": sum(t["_stats"]),
                "ga_calls": len(t["_run_ga"]),
                "ga_events": int(self.run.counters["ga_events"].sum()) - ga0,
            }
        )

    def ga_calls_per_step(self) -> float:
        """Steps with a GA call (some seed's GA fired) per step, over the timed blocks."""
        return sum(x["ga_calls"] for x in self.blocks) / sum(x["steps"] for x in self.blocks)

    def summary(self, ref_rate: float | None = None) -> dict:
        """Medians and shares over the blocks. The blocks of a large case are too short to hold a
        representative number of GA calls (they come in bursts, only in explore trials), so the
        host share is also given at `ref_rate` GA calls per step of ONE seed (from a long-timed
        case), taken as independent across the S seeds: 1 - (1 - ref_rate)^S calls per step,
        each costing the median GA call of this case (warm-up included)."""
        b = self.blocks
        total = sum(x["wall_s"] for x in b)
        steps = sum(x["steps"] for x in b)
        step_kernel = sum(x["step_kernel_s"] for x in b)
        gather_insert = sum(x["gather_insert_s"] for x in b)
        ga_host = sum(x["ga_host_s"] for x in b)
        ga = gather_insert + ga_host
        calls = sum(x["ga_calls"] for x in b)
        kernels = step_kernel + sum(x["gather_insert_s"] + x["stats_s"] for x in b)
        ga_call_ms = 1e3 * float(np.median(self.ga_call_s))
        out = {
            "name": self.name,
            "net": self.net,
            "N": self.n,
            "S": self.n_seeds,
            "env_steps_per_s": float(np.median([x["env_steps"] / x["wall_s"] for x in b])),
            "ms_per_step": 1e3 * total / steps,
            "step_kernel_ms_per_step": 1e3 * step_kernel / steps,
            "host_share": (total - step_kernel) / total,
            "outside_kernels_share": (total - kernels) / total,
            "ga_host_share": ga_host / total,
            "gather_insert_share": gather_insert / total,
            "ga_calls_per_step": self.ga_calls_per_step(),
            "ga_events_per_seed_step": sum(x["ga_events"] for x in b) / (steps * self.n_seeds),
            "ga_call_ms_median": ga_call_ms,
            "ga_calls_timed": len(self.ga_call_s),
            # Of the GA calls inside the blocks: the two kernels vs ga.mutate and its loop.
            "gather_insert_ms_per_call": 1e3 * gather_insert / calls if calls else None,
            "ga_host_ms_per_call": 1e3 * ga_host / calls if calls else None,
            "cores_busy": sum(x["cpu_s"] for x in b) / total,
            "blocks": b,
        }
        if ref_rate is not None:
            ref_calls = 1.0 - (1.0 - ref_rate) ** self.n_seeds
            rest_ms = 1e3 * (total - step_kernel - ga) / steps
            host_ms = rest_ms + ref_calls * ga_call_ms
            out["ref_ga_calls_per_seed_step"] = ref_rate
            out["host_share_at_ref_rate"] = host_ms / (host_ms + out["step_kernel_ms_per_step"])
        return out


# ------------------------------------------------------------------------------- xcsf


class GridWorldNp:
    """Host side: the grid world of `envs.gridworld` in numpy (same rules, for xcsf).

    4 actions (N, E, S, W) of `step`, clipped at the walls; a uniform non-goal start; the trial ends
    at x + y > goal with reward 1000 (0 otherwise) or after `cap` moves; the agent perceives
    clip(x (1 + u), 0, 1), u ~ U(-noise, noise) per axis. As in the JAX env, each axis is an anchor
    (start or wall) plus an integer count of moves, so the lattice does not drift.
    """

    MOVES = np.array([[0, 1], [1, 0], [0, -1], [-1, 0]])

    def __init__(self, seed: int, step: float = 0.05, noise: float = 0.05, cap: int = 200) -> None:
        self.rng = np.random.default_rng(seed)
        self.step_size, self.noise, self.cap = step, noise, cap
        self.goal, self.reward, self.tol = 1.9, 1000.0, 1e-5

    def _pos(self) -> np.ndarray:
        return self.anchor + self.offset * self.step_size

    def _perceive(self) -> np.ndarray:
        u = self.rng.uniform(-self.noise, self.noise, 2)
        return np.clip(self._pos() * (1 + u), 0.0, 1.0)

    def reset(self) -> np.ndarray:
        while True:
            self.anchor = self.rng.uniform(0.0, 1.0, 2)
            if self.anchor.sum() <= self.goal + self.tol:
                break
        self.offset = np.zeros(2, np.int64)
        self.steps = 0
        return self._perceive()

    def act(self, action: int) -> tuple[np.ndarray, float, bool, bool]:
        """Returns (observation, reward, goal reached, trial over)."""
        offset = self.offset + self.MOVES[action]
        target = self.anchor + offset * self.step_size
        hit = (target < 0) | (target > 1)
        self.anchor = np.where(hit, np.clip(target, 0.0, 1.0), self.anchor)
        self.offset = np.where(hit, 0, offset)
        self.steps += 1
        goal = bool(self._pos().sum() > self.goal + self.tol)
        return self._perceive(), self.reward if goal else 0.0, goal, goal or self.steps >= self.cap


def make_xcsf(n: int, seed: int):
    """An xcsf.XCS in multistep RL mode, one thread, with the paper's XCSF parameters where xcsf
    has them (beta, eps0 = 0.005 x 1000 absolute, alpha, nu, theta_GA, theta_del, gamma, cap) and
    neural rules of 1-16 logistic hidden neurons that grow and shrink by mutation."""
    import xcsf  # optional peer (pyproject extra "xcsf")

    cfg = XCSFConfig(N=n)
    hidden = {
        "type": "connected",
        "activation": "logistic",
        "n_init": cfg.initial_hidden,
        "n_max": MAX_HIDDEN,
        "max_neuron_grow": 1,
        "evolve_weights": True,
        "evolve_neurons": True,
        "evolve_connect": True,
    }
    # ceil(log2(4)) action bits + 1 match neuron, as xcsf's rule_neural requires.
    output = {"type": "connected", "activation": "logistic", "n_init": 3}
    output |= {"evolve_weights": True, "evolve_connect": True}
    return xcsf.XCS(
        x_dim=2,
        y_dim=1,
        n_actions=4,
        omp_num_threads=1,
        random_state=seed,
        pop_size=n,
        pop_init=True,
        beta=cfg.beta,
        e0=cfg.eps0_abs,
        alpha=cfg.alpha,
        nu=cfg.nu,
        delta=cfg.delta,
        theta_del=cfg.theta_del,
        init_fitness=cfg.fitness_init,
        init_error=cfg.error_init,
        gamma=cfg.gamma,
        teletransportation=200,
        ea={"select_type": "roulette", "theta_ea": cfg.theta_ga, "lambda": 2, "p_crossover": 0.0},
        condition={"type": "rule_neural", "args": {"layer_0": hidden, "layer_1": output}},
        prediction={
            "type": "nlms_linear",
            "args": {"x0": cfg.x0, "eta": cfg.eta, "evolve_eta": False},  # N-XCSF's fixed eta
        },
    )


class XcsfCase:
    """Host side: one xcsf run on `GridWorldNp`, timed one explore + exploit pair per block."""

    def __init__(self, n: int, seed: int = 0) -> None:
        self.n = n
        self.name = f"xcsf rule_neural N={n} S=1"
        self.xcs = make_xcsf(n, seed)
        self.env = GridWorldNp(seed)
        self.explore = True
        self.blocks: list[dict] = []

    def trial(self) -> int:
        xcs, env = self.xcs, self.env
        obs = env.reset()
        xcs.init_trial()
        steps = 0
        over = False
        while not over:
            xcs.init_step()
            obs, reward, goal, over = env.act(xcs.decision(obs, self.explore))
            xcs.update(reward, goal)
            xcs.end_step()
            steps += 1
        xcs.end_trial()
        self.explore = not self.explore
        return steps

    def warm_up(self, trials: int) -> dict:
        start = time.perf_counter()
        steps = sum(self.trial() for _ in range(trials))
        return {"trials": trials, "steps": steps, "s": time.perf_counter() - start}

    def block(self, _seconds: float) -> None:
        cpu0, start = time.process_time(), time.perf_counter()
        steps = self.trial() + self.trial()
        wall = time.perf_counter() - start
        self.blocks.append(
            {"env_steps": steps, "wall_s": wall, "cpu_s": time.process_time() - cpu0}
        )

    def summary(self) -> dict:
        b = self.blocks
        total = sum(x["wall_s"] for x in b)
        return {
            "name": self.name,
            "N": self.n,
            "S": 1,
            "env_steps_per_s": float(np.median([x["env_steps"] / x["wall_s"] for x in b])),
            "ms_per_step": 1e3 * total / sum(x["env_steps"] for x in b),
            "pset_size": int(self.xcs.pset_size()),
            "cores_busy": sum(x["cpu_s"] for x in b) / total,
            "blocks": b,
        }


def xcsf_check(n: int) -> str | None:
    """Host side: build xcsf and run one trial in a subprocess (xcsf's C code exits the process on
    a bad setting); None if that worked, else why not."""
    code = f"from experiments.bench.engine import XcsfCase; XcsfCase({n}).trial(); print('ok')"
    try:
        p = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=600
        )
    except subprocess.TimeoutExpired:
        return "xcsf check timed out after 600 s"
    if p.returncode == 0 and p.stdout.strip().endswith("ok"):
        return None
    detail = (p.stderr.strip() or p.stdout.strip())[-2000:]
    if "No module named 'xcsf'" in detail:
        detail += f"\ninstall with: {XCSF_INSTALL}"
    return f"exit {p.returncode}: {detail}"


# ------------------------------------------------------------------------------- rollout


def rollout_population(n: int, config: XCSFConfig, key: jax.Array):
    """n random SNN networks (ROLLOUT_HIDDEN of max_hidden alive, live links enabled), x, state."""
    net, _ = random_networks(key, n, config, 2, n_hidden=ROLLOUT_HIDDEN)
    state = networks.initial_state("snn", n, 2, config)
    return net, jnp.array([0.3, 0.7], jnp.float32), state


class RolloutCase:
    """Host side: one jitted 5-step LIF rollout of n classifiers (vmapped over n_seeds seeds, as
    inside the step kernel), timed call by call in blocks."""

    def __init__(self, n: int, n_seeds: int) -> None:
        self.n, self.n_seeds = n, n_seeds
        self.name = f"LIF rollout N={n} S={n_seeds}"
        cfg = engine_config("snn", n)
        net, self.x, state = rollout_population(n, cfg, jax.random.PRNGKey(0))
        self.floor = read_floor(net)

        def one(net, x, state):
            return networks.evaluate("snn", net, x, state, cfg)

        self.fn = jax.jit(one if n_seeds == 1 else jax.vmap(one, in_axes=(0, None, 0)))
        if n_seeds > 1:
            net, state = jax.tree.map(
                lambda a: jnp.broadcast_to(a, (n_seeds,) + a.shape), (net, state)
            )
        self.net, self.state = net, state
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def warm_up(self) -> dict:
        start = time.perf_counter()
        jax.block_until_ready(self.fn(self.net, self.x, self.state))
        return {"compile_s": time.perf_counter() - start}

    def block(self, seconds: float) -> None:
        """Calls for at least `seconds` (and 3 calls)."""
        start = time.perf_counter()
        calls = 0
        while calls < 3 or time.perf_counter() - start < seconds:
            c0, t0 = time.process_time(), time.perf_counter()
            jax.block_until_ready(self.fn(self.net, self.x, self.state))
            self.wall.append(time.perf_counter() - t0)
            self.cpu.append(time.process_time() - c0)
            calls += 1

    def summary(self) -> dict:
        h = MAX_HIDDEN
        return {
            "name": self.name,
            "N": self.n,
            "S": self.n_seeds,
            "calls": len(self.wall),
            "median_ms": 1e3 * float(np.median(self.wall)),
            "min_ms": 1e3 * float(np.min(self.wall)),
            "cpu_median_ms": 1e3 * float(np.median(self.cpu)),
            "read_floor": self.floor,
            # 5 sub-steps of the padded matvecs, hidden [H, I+H] and output [O, H] (O = 3).
            "padded_mflop": 5 * 2 * (h * (2 + h) + 3 * h) * self.n * self.n_seeds / 1e6,
        }


def read_floor(net) -> dict:
    """What a rollout of one seed cannot beat here: one pass over its weights and link mask (numpy,
    bandwidth bound), best of 20."""
    weights, enabled = np.asarray(net.weights), np.asarray(net.enabled)
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        weights.max()
        np.count_nonzero(enabled)
        times.append(time.perf_counter() - t0)
    n_bytes = weights.nbytes + enabled.nbytes
    return {"bytes": n_bytes, "ms": 1e3 * min(times), "GBps": n_bytes / min(times) / 1e9}


# ------------------------------------------------------------------------------- memory


def _proc_status_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"{field} not in /proc/self/status")


def memory_child(n_seeds: int, n: int, steps: int) -> dict:
    """Host side, in its own process: RSS after imports, after building and prefilling an SNN Run
    of S seeds at N, after its first step (compilation), and the peak (VmHWM) and final RSS after
    `steps` steps (GA calls included: prefilled, its first GA event comes at once)."""
    jax.devices()  # the backend's own memory belongs to the baseline
    base = _proc_status_kb("VmRSS")
    case = EngineCase("snn", n, n_seeds)
    built = _proc_status_kb("VmRSS")
    state_bytes = sum(leaf.nbytes for leaf in jax.tree.leaves(case.run.state))
    case.run.step()
    first = _proc_status_kb("VmRSS")
    for _ in range(steps - 1):
        case.run.step()
    peak, final = _proc_status_kb("VmHWM"), _proc_status_kb("VmRSS")
    mb = 1 / 1024
    return {
        "S": n_seeds,
        "N": n,
        "max_hidden": MAX_HIDDEN,
        "steps": steps,
        "ga_calls": len(case.timers["_run_ga"].times),
        "state_mb_per_seed": state_bytes / 2**20 / n_seeds,
        "baseline_mb": base * mb,
        "after_build_mb": built * mb,
        "after_first_step_mb": first * mb,
        "peak_mb": peak * mb,
        "final_mb": final * mb,
        "peak_per_seed_mb": (peak - base) * mb / n_seeds,
        "resident_per_seed_mb": (final - base) * mb / n_seeds,
    }


def memory_fit(memory: list[dict]) -> dict | None:
    """Peak RSS over baseline as fixed + per-seed (a line through the smallest and largest S)."""
    ok = sorted((m for m in memory if "error" not in m), key=lambda m: m["S"])
    if len(ok) < 2:
        return None
    lo, hi = ok[0], ok[-1]
    per_seed = (hi["peak_mb"] - lo["peak_mb"]) / (hi["S"] - lo["S"])
    return {
        "per_seed_mb": per_seed,
        "fixed_mb": lo["peak_mb"] - lo["baseline_mb"] - per_seed * lo["S"],
        "from_S": [lo["S"], hi["S"]],
    }


def bench_memory(n_seeds: int, n: int, steps: int) -> dict:
    """Run `memory_child` in a fresh interpreter and return its figures (or the error)."""
    cmd = [sys.executable, "-m", "experiments.bench.engine", "--memory-child", str(n_seeds)]
    cmd += ["--memory-n", str(n), "--memory-steps", str(steps)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        return {"S": n_seeds, "N": n, "error": p.stderr.strip()[-2000:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------- driver


def run_rounds(cases: list, rounds: int, block_s: float) -> list[tuple[float, ...]]:
    """Every case one block per round, in turn; returns the load average after each round."""
    loads = []
    for r in range(rounds):
        for case in cases:
            case.block(block_s)
        loads.append(os.getloadavg())
        print(f"round {r + 1}/{rounds} done, load average {loads[-1]}", flush=True)
    return loads


def per_round_ratio(a: EngineCase, b: XcsfCase) -> float:
    """Median over rounds of a's env steps/s over b's (cases timed in the same rounds)."""
    return float(
        np.median(
            [
                (x["env_steps"] / x["wall_s"]) / (y["env_steps"] / y["wall_s"])
                for x, y in zip(a.blocks, b.blocks, strict=True)
            ]
        )
    )


def reference_rate(engine: dict, net: str) -> float | None:
    """GA calls per step of one seed: from the one-seed case of `net` timed over the most steps."""
    ones = [c for (k, _, s), c in engine.items() if k == net and s == 1]
    if not ones:
        return None
    return max(ones, key=lambda c: sum(x["steps"] for x in c.blocks)).ga_calls_per_step()


def kernel_breakdown(engine: list[dict], rollouts: list[dict]) -> list[dict]:
    """For SNN configs with a rollout of the same (N, S): how much of the step kernel the match
    rollout is (the step kernel runs one rollout per step, more when it covers)."""
    out = []
    for e in engine:
        for r in rollouts:
            if e["net"] == "snn" and (e["N"], e["S"]) == (r["N"], r["S"]):
                out.append(
                    {
                        "name": e["name"],
                        "step_kernel_ms": e["step_kernel_ms_per_step"],
                        "rollout_ms": r["median_ms"],
                        "rollout_share_of_step_kernel": r["median_ms"]
                        / e["step_kernel_ms_per_step"],
                    }
                )
    return out


def targets(
    engine: dict, summaries: list[dict], xcsf_cases: dict, rollouts: list[dict], memory: list[dict]
) -> list[dict]:
    """Each target with its measured value and whether it was reached (None: not measured)."""
    out = []

    def add(name: str, value: float | None, limit: float, above: bool, note: str = "") -> None:
        reached = None if value is None else bool(value >= limit if above else value < limit)
        out.append({"target": name, "value": value, "limit": limit, "reached": reached})
        out[-1]["note"] = note

    base = xcsf_cases.get(2000)
    for s, key in ((16, "snn16_vs_xcsf"), (1, "snn1_vs_xcsf")):
        case = engine.get(("snn", 2000, s))
        value = per_round_ratio(case, base) if case and base else None
        add(f"SNN N=2000 S={s} env steps/s / xcsf N=2000", value, TARGETS[key], True)
    big = [r for r in rollouts if (r["N"], r["S"]) == (20000, 1)]
    add(
        "one 5-step LIF rollout, N=20000 (ms)",
        big[0]["median_ms"] if big else None,
        TARGETS["rollout_ms"],
        False,
        f"read floor {big[0]['read_floor']['ms']:.2f} ms" if big else "",
    )
    # Judged on the larger of the measured share and the share at the reference GA rate.
    wide = [
        (max(e["host_share"], e.get("host_share_at_ref_rate", 0.0)), e["name"])
        for e in summaries
        if e["N"] == 20000
    ]
    worst = max(wide) if wide else None
    add(
        "host share at N=20000 (worst config)",
        worst[0] if worst else None,
        TARGETS["host_share"],
        False,
        worst[1] if worst else "",
    )
    ok = [m for m in memory if "error" not in m and m["N"] == 20000]
    worst_mem = max(ok, key=lambda m: m["peak_per_seed_mb"]) if ok else None
    add(
        "peak RSS per seed at N=20000, H=16 (MB, worst S)",
        worst_mem["peak_per_seed_mb"] if worst_mem else None,
        TARGETS["memory_mb_per_seed"],
        False,
        f"S={worst_mem['S']}" if worst_mem else "",
    )
    return out


def report(result: dict) -> None:
    """Host side: print the tables of a finished result."""
    rows = [
        [
            e["name"],
            f"{e['env_steps_per_s']:.0f}",
            f"{e['ms_per_step']:.1f}",
            f"{e['step_kernel_ms_per_step']:.1f}",
            f"{100 * e['host_share']:.1f}",
            f"{100 * e['host_share_at_ref_rate']:.1f}" if "host_share_at_ref_rate" in e else "",
            f"{100 * e['outside_kernels_share']:.1f}",
            f"{e['ga_calls_per_step']:.3f}",
            f"{e['ga_call_ms_median']:.1f}",
            f"{e['cores_busy']:.2f}",
        ]
        for e in result["engine"]
    ]
    rows += [
        [x["name"], f"{x['env_steps_per_s']:.0f}", f"{x['ms_per_step']:.2f}"]
        + [""] * 6
        + [f"{x['cores_busy']:.2f}"]
        for x in result["xcsf"]["cases"]
    ]
    header = ["case", "env steps/s", "ms/step", "kernel ms/step", "host %", "host % @ref GA"]
    header += ["outside kernels %", "GA calls/step", "GA ms/call", "cores busy"]
    print(format_table(header, rows))
    if result["xcsf"]["error"]:
        print(f"xcsf not measured: {result['xcsf']['error']}")
    for r in result["rollout"]:
        floor = r["read_floor"]
        print(
            f"{r['name']}: median {r['median_ms']:.2f} ms (min {r['min_ms']:.2f}, cpu "
            f"{r['cpu_median_ms']:.2f}) over {r['calls']} calls, {r['padded_mflop']:.0f} MFLOP "
            f"padded; one seed's {floor['bytes'] / 1e6:.1f} MB of weights and mask read once: "
            f"{floor['ms']:.2f} ms ({floor['GBps']:.1f} GB/s)"
        )
    for e in result["engine"]:
        if e["gather_insert_ms_per_call"] is not None:
            print(
                f"{e['name']}: a GA call in the timed blocks: gather + insert kernels "
                f"{e['gather_insert_ms_per_call']:.1f} ms, ga.mutate and its loop "
                f"{e['ga_host_ms_per_call']:.1f} ms"
            )
    for k in result["kernel_breakdown"]:
        print(
            f"{k['name']}: rollout {k['rollout_ms']:.1f} ms of {k['step_kernel_ms']:.1f} ms step "
            f"kernel ({100 * k['rollout_share_of_step_kernel']:.0f}%)"
        )
    for m in result["memory"]:
        if "error" in m:
            print(f"memory S={m['S']}: failed: {m['error']}")
        else:
            print(
                f"memory N={m['N']} S={m['S']}: RSS {m['baseline_mb']:.0f} MB after imports, "
                f"{m['after_build_mb']:.0f} built, {m['after_first_step_mb']:.0f} after step 1, "
                f"peak {m['peak_mb']:.0f} -> {m['peak_per_seed_mb']:.1f} MB/seed peak "
                f"(run state {m['state_mb_per_seed']:.1f} MB/seed), "
                f"{m['resident_per_seed_mb']:.1f} MB/seed resident at the end"
            )
    fit = result["memory_fit"]
    if fit:
        print(
            f"memory: peak over baseline = {fit['fixed_mb']:.0f} MB + {fit['per_seed_mb']:.1f} MB"
            f" x S (from S = {fit['from_S']})"
        )
    verdict = {True: "yes", False: "NO", None: "not measured"}
    print(
        format_table(
            ["target", "value", "limit", "reached", "note"],
            [
                [
                    t["target"],
                    "n/a" if t["value"] is None else f"{t['value']:.3g}",
                    f"{t['limit']:g}",
                    verdict[t["reached"]],
                    t["note"],
                ]
                for t in result["targets"]
            ],
        )
    )


def bench(profile: dict, command: str, with_xcsf: bool = True) -> dict:
    """Host side: every measurement of a profile (see PROFILES), as one JSON-ready dict."""
    wall0 = time.perf_counter()
    load_before = os.getloadavg()

    mem = profile["memory"]
    print(f"memory subprocesses (N={mem['N']}, S={mem['seeds']}) ...", flush=True)
    memory = [bench_memory(s, mem["N"], mem["steps"]) for s in mem["seeds"]]

    xcsf_error = xcsf_check(min(profile["xcsf_sizes"])) if with_xcsf else "skipped (--no-xcsf)"
    xcsf_cases = {}
    if xcsf_error is None:
        xcsf_cases = {n: XcsfCase(n) for n in profile["xcsf_sizes"]}
    warmups = {}
    for case in xcsf_cases.values():
        print(f"warming up {case.name} ...", flush=True)
        warmups[case.name] = case.warm_up(profile["warmup_trials"])

    engine = {}
    for net, n, s in profile["engine"]:
        case = EngineCase(net, n, s)
        print(f"warming up {case.name} ...", flush=True)
        warmups[case.name] = case.warm_up(profile["warmup_steps"])
        engine[(net, n, s)] = case

    rollout_cases = [RolloutCase(n, s) for n, s in profile["rollouts"]]
    for case in rollout_cases:
        warmups[case.name] = case.warm_up()

    cases = [*engine.values(), *xcsf_cases.values(), *rollout_cases]
    loads = run_rounds(cases, profile["rounds"], profile["block_s"])
    rollouts = [c.summary() for c in rollout_cases]
    summaries = [c.summary(reference_rate(engine, net)) for (net, _, _), c in engine.items()]
    result = {
        "command": command,
        "utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": {
            **machine_info(),
            "command": command,
            "cpus_usable": len(os.sched_getaffinity(0)),
        },
        "load_average_before": load_before,
        "load_average_per_round": loads,
        "profile": profile,
        # The SNN cases' LIF kernel: engine_config's default snn_kernel ("auto") resolved.
        "snn_kernel": "native" if native.use_native(engine_config("snn", 2).snn_kernel) else "xla",
        "steady_state": (
            "populations prefilled with N random covering-style networks (num 1, ts = -theta_GA);"
            " engine warm-up: first step, then until every seed had a GA event and at least"
            " warmup_steps steps; xcsf: pop_init=True, then warmup_trials trials"
        ),
        "warm_up": warmups,
        "engine": summaries,
        "xcsf": {
            "version": None if xcsf_error else metadata.version("xcsf"),
            "error": xcsf_error,
            "install": XCSF_INSTALL,
            "cases": [c.summary() for c in xcsf_cases.values()],
        },
        "rollout": rollouts,
        "kernel_breakdown": kernel_breakdown(summaries, rollouts),
        "memory": memory,
        "memory_fit": memory_fit(memory),
        "targets": targets(engine, summaries, xcsf_cases, rollouts, memory),
    }
    result["total_wall_s"] = time.perf_counter() - wall0
    return result


def save(result: dict, out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"bench_{datetime.now(UTC):%Y%m%dT%H%M%SZ}.json"
    write_json(path, result)
    return path


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer configurations, shorter timing")
    parser.add_argument("--no-xcsf", action="store_true", help="skip the xcsf comparison")
    parser.add_argument("--out", type=Path, default=OUT_DIR, help="results folder")
    # The memory figure's subprocess (see `bench_memory`).
    parser.add_argument("--memory-child", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--memory-n", type=int, default=20000, help=argparse.SUPPRESS)
    parser.add_argument("--memory-steps", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.memory_child:
        print(json.dumps(memory_child(args.memory_child, args.memory_n, args.memory_steps)))
        return {}
    command = " ".join(
        ["python -m experiments.bench.engine", *(sys.argv[1:] if argv is None else argv)]
    )
    result = bench(PROFILES["quick" if args.quick else "full"], command, not args.no_xcsf)
    path = save(result, args.out)
    report(result)
    print(f"saved {path} ({result['total_wall_s']:.0f} s)")
    return result


if __name__ == "__main__":
    main()
