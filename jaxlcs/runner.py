"""Host side of a run: S seeds of N-XCSF stepped together, the GA's mutation on the host, curves,
checkpoints.

Steps run in a device loop: one jitted call (`Run.advance`) steps every seed (a seed-vmapped
`xcsf.Kernels.step`: matching with covering, action choice, reinforcement, the environment step and
trial resets) until an active seed's trial ends or its GA fires, or for `Run.steps_per_call` steps.
What it returns to the host is small (the counters of its steps, and the last step's per-seed flags
and parent indices, packed into one array). Only when a GA fires does the host gather the parents'
rows, mutate them with `jaxlcs.ga` (numpy, one Generator per seed) and send the offspring back to a
second jitted call that merges or inserts them and deletes (SPEC 1.14-1.16): for every seed at
once, or once per seed whose GA fired when those are few, so that one seed's GA does not pay for
the others' populations. The host's work thus comes after the same steps as in a step-by-step
loop, and the results do not depend on how many steps a call makes.

Seeds finish their trial budget at different steps; a finished seed keeps stepping with the others
(its results are already recorded and the host stops running its GA), so no whole-population
select is paid to freeze it.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

import envs
from jaxlcs import _malloc, ga, metrics, tcs, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import empty, population_stats

STAT_NAMES = (
    "macroclassifiers",
    "microclassifiers",
    "connected",
    "hidden",
    "connectivity",
    "mu",
    "psi",
    "omega",
    "tau",
)
_TRIAL_KIND = {xcsf.EXPLORE: "explore", xcsf.EXPLOIT: "exploit", xcsf.PROBE: "probe"}
# 2: SeedState gained the TCS fields; 3: every field present (older layouts are not migrated)
CHECKPOINT_VERSION = 3


_INSERT_KEY = 0x47A  # folded into a seed's key for the deletions of an insertion


def _host_rng(seed: int) -> np.random.Generator:
    """The GA's numpy Generator of a run seed (a stream apart from the device keys)."""
    return np.random.default_rng([int(seed), 0x6A61786C])


@dataclasses.dataclass(frozen=True)
class _OutLayout:
    """How the last step's `xcsf.StepOut` of an `advance` call travels to the host: its fields,
    all integer or bool, packed into one int32 row per seed on device, unpacked on the host."""

    treedef: object
    shapes: tuple
    dtypes: tuple

    @classmethod
    def of(cls, out_spec) -> _OutLayout:
        leaves, treedef = jax.tree.flatten(out_spec)
        for leaf in leaves:
            if not (jnp.issubdtype(leaf.dtype, jnp.integer) or leaf.dtype == jnp.bool_):
                raise TypeError(f"StepOut fields must be integer or bool, got {leaf.dtype}")
        return cls(treedef, tuple(x.shape for x in leaves), tuple(x.dtype for x in leaves))

    @property
    def size(self) -> int:
        return sum(int(np.prod(shape)) for shape in self.shapes)

    def pack(self, out) -> jax.Array:
        """One seed's StepOut -> [size] int32 (device side)."""
        return jnp.concatenate([jnp.ravel(a).astype(jnp.int32) for a in jax.tree.leaves(out)])

    def unpack(self, packed: np.ndarray):
        """[S, size] packed rows -> StepOut of numpy arrays with a leading seed axis (host)."""
        sizes = [int(np.prod(shape)) for shape in self.shapes]
        parts = np.split(packed, np.cumsum(sizes)[:-1], axis=1)
        leaves = [
            p.reshape(packed.shape[:1] + shape).astype(dtype)
            for p, shape, dtype in zip(parts, self.shapes, self.dtypes, strict=True)
        ]
        return jax.tree.unflatten(self.treedef, leaves)


def probe_optimal(config: XCSFConfig, goal: bool, steps: int, opt: int, formations: int) -> bool:
    """Whether a probe counts as optimal by the exact rule (SPEC 5.2): it reached the goal in
    exactly n* = `opt` moves of its jittered start and, under TCS, with the fewest [M] formations,
    ceil(n* / timeout). This is what the recorded `probe_optimal` curve holds, whatever rule
    `Run.results` reports stability by (`probe_rules`)."""
    timeout = config.timeout if config.tcs else None
    return bool(metrics.probe_is_optimal(goal, steps, opt, formations, timeout, rule="exact"))


def unjittered_probe_optimum(env, params) -> int:
    """n* from the unjittered probe start, the env's `probe_optimum(params)` (the grid's: 29 at
    step 0.05, 281 at 0.005): the bound of the "unjittered" probe rule (`metrics`)."""
    return int(env.probe_optimum(params))


def resolve_env(env, env_params=None) -> tuple[str, object, object]:
    """Host side: `(label, env, params)` for what `Run` and `jaxlcs.train` accept as an env: a
    registered name (`envs.known()`), an env object of the `envs.base` contract, or a gymnax
    environment (wrapped by `envs.gymnax_env.wrap`). `env_params` default to the env's own; they
    are validated."""
    if isinstance(env, str):
        obj, label = envs.shared(env), env
    elif _is_gymnax(env):
        from envs.gymnax_env import wrap

        obj, label = wrap(env), type(env).__name__
        if env_params is not None and not isinstance(env_params, type(obj.default_params)):
            env_params = obj.default_params.replace(inner=env_params)
    elif all(hasattr(env, a) for a in ("reset", "step", "num_actions", "obs_size")):
        obj, label = env, getattr(env, "name", type(env).__name__)
    else:
        raise ValueError(
            f"env must be a registered name ({', '.join(envs.known())}), an environment with "
            f"reset, step, num_actions and obs_size (envs.base.Environment), or a gymnax "
            f"environment; got {type(env).__name__}"
        )
    params = obj.default_params if env_params is None else env_params
    if hasattr(obj, "validate_params"):
        obj.validate_params(params)
    if hasattr(obj, "reset_probe") and not hasattr(obj, "probe_optimum"):
        raise ValueError(
            f"{label} has reset_probe but no probe_optimum(params), the probes' optimum from "
            "their unjittered start (envs.base): add it, or drop reset_probe"
        )
    return label, obj, params


def _is_gymnax(env) -> bool:
    return hasattr(env, "observation_space") and not hasattr(env, "obs_size")


def probe_rules(curves: dict, config: XCSFConfig, n_star: int) -> dict[str, np.ndarray]:
    """{rule: [K] bool} for every rule of `metrics.PROBE_RULES`: which of a seed's probes count as
    optimal (by moves; under TCS also the fewest formations, as the `probe_optimal` curve).

    curves: the seed's curves; n_star: `unjittered_probe_optimum`. The "exact" rule is the
    recorded `probe_optimal` curve itself."""
    exact = np.asarray(curves["probe_optimal"], bool)
    steps = np.asarray(curves["probe_steps"], int)
    goal = np.asarray(curves["probe_goal"], bool)
    timeout = config.timeout if config.tcs else None
    formations = curves.get("probe_formations") if config.tcs else None
    out = {"exact": exact}
    for rule in metrics.PROBE_RULES:
        if rule != "exact":
            out[rule] = metrics.probe_is_optimal(
                goal, steps, curves["probe_opt"], formations, timeout, "moves", rule, n_star
            )
    return out


def step_counter_names(config: XCSFConfig) -> list[str]:
    """The per-step counters `advance` sums on device, in the column order of `_step_counts`."""
    names = ["cover_failures"]
    if config.tcs:
        # Each TCS counter once over all trials and once over exploit trials only
        # ("exploit_<name>"): the switch shares of the paper's robot run (Sect. 9) are about
        # what the learnt policy does, which explore trials' roulette choices blur.
        per_step = [*tcs.REASONS, "action_switches"]
        names += per_step + [f"exploit_{n}" for n in per_step]
    return names


def _step_counts(out, active: jax.Array, config: XCSFConfig) -> jax.Array:
    """[S, len(step_counter_names)] int32: this step's counts of the seeds that are `active`."""
    cols = [out.cover_failed]
    if config.tcs:
        per_step = [out.reason == i for i in range(len(tcs.REASONS))] + [out.switched]
        exploit = out.mode == xcsf.EXPLOIT
        cols += per_step + [c & exploit for c in per_step]
    return (jnp.stack(cols, axis=-1) & active[:, None]).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class _Compiled:
    kernels: xcsf.Kernels
    init: object
    advance: object  # (state, active, max_steps) -> (state, packed StepOut, counts, steps)
    out_layout: _OutLayout
    gather: object
    insert: object  # every seed's insertion in one call
    insert_at: object  # one seed's (per device), on the batched state
    stats: object
    step_one: object  # one seed's step, unbatched (`Run.play_steps`)
    start_one: object  # one seed's `start_trial`, unbatched
    plays: dict  # record function -> jitted device trial (`Run.play`)


_COMPILED: dict = {}


def _compiled(env, config: XCSFConfig, probes: bool, params, n_devices: int = 1) -> _Compiled:
    """The jitted, seed-vmapped functions of one experiment, shared by every `Run` of it (so tests
    and resumed runs compile once per process). Keyed by the env object itself (its identity:
    `envs.shared` gives one object per registered name), never by a name, so a redefined env
    compiles afresh."""
    cache_key = (env, config, probes, repr(params), n_devices)
    if cache_key not in _COMPILED:
        _COMPILED[cache_key] = _build(env, config, probes, params, n_devices)
    return _COMPILED[cache_key]


def device_count(n_seeds: int, devices: int | None = None) -> int:
    """How many devices S seeds are split over: `devices` if given (it must divide S and be
    available), else the largest count of the available devices that divides S."""
    available = jax.local_device_count()
    if devices is None:
        return max(d for d in range(1, available + 1) if n_seeds % d == 0)
    if not isinstance(devices, int) or not 1 <= devices <= available:
        raise ValueError(
            f"devices must be an integer in [1, {available}] (the available devices; for more "
            f"CPU devices set JAX_NUM_CPU_DEVICES before starting), got {devices!r}"
        )
    if n_seeds % devices:
        raise ValueError(f"devices ({devices}) must divide the number of seeds ({n_seeds})")
    return devices


_SEED = jax.sharding.PartitionSpec("seed")
_SHARED = jax.sharding.PartitionSpec()


def _per_seed(n_devices: int):
    """`jit(f)` for a seed-vmapped f; with several devices, each runs f on its share of the seeds
    (`shard_map` over the leading seed axis of every argument and result, unless `in_specs` /
    `out_specs` say which are shared)."""
    if n_devices == 1:
        return lambda f, in_specs=_SEED, out_specs=_SEED, **kw: jax.jit(f, **kw)
    mesh = jax.sharding.Mesh(np.array(jax.devices()[:n_devices]), ("seed",))

    def wrap(f, in_specs=_SEED, out_specs=_SEED, **kw):
        return jax.jit(
            jax.shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False),
            **kw,
        )

    return wrap


def _build(env, config: XCSFConfig, probes: bool, params, n_devices: int = 1) -> _Compiled:
    k = xcsf.Kernels(env, params, config, probes)

    def init_one(key):
        return k.init(key, empty(config, k.n_inputs, k.n_actions))

    def gather_one(pop, idx):
        take = lambda a: a[idx]  # noqa: E731 - [2, 2] indices -> [2, 2, ...] rows
        return {
            "net": jax.tree.map(take, pop.net),
            "rates": take(pop.rates),
            "pred_w": take(pop.pred_w),
            "error": take(pop.error),
            "fitness": take(pop.fitness),
            "num": take(pop.num),
            "as_size": take(pop.as_size),
        }

    merge_rates = config.merge_on == "genome"

    def insert_one(s, *rows):
        key = jax.random.fold_in(s.key, _INSERT_KEY)
        pop, born = xcsf.insert_offspring(s.pop, key, *rows, config, merge_rates)
        return k.forget_born(s.replace(pop=pop), born)

    def insert_at(state, seed, *rows):
        # One seed's insertion on the (device's share of the) batched state: seed [1] its index
        # there, rows [1, ...] its offspring. Its slice goes in and the result is written back
        # (the state is donated), except for the networks, the bulk of it: they are only read,
        # in the batched arrays (`xcsf.identical` with a seed), and the offspring's are written
        # there.
        i = seed[0]
        net_rows, *rest_rows = jax.tree.map(lambda a: a[0], rows)
        nets = state.pop.net
        rest = state.replace(pop=state.pop.replace(net=None))
        one = jax.tree.map(lambda a: a[i], rest)
        key = jax.random.fold_in(one.key, _INSERT_KEY)
        pop, born, slots = xcsf.insert_offspring_rows(
            one.pop, key, net_rows, *rest_rows, config, merge_rates, nets_at=(nets, i)
        )
        new = k.forget_born(one.replace(pop=pop), born)
        rest = jax.tree.map(lambda a, b: a.at[i].set(b), rest, new)
        nets = xcsf.write_networks(nets, slots, net_rows, seed=i)
        cache = xcsf.write_cache(rest.pop.cache, slots, net_rows, config, k.n_inputs, seed=i)
        # whash holds the offspring's hashes already (xcsf.insert_offspring_rows).
        return rest.replace(pop=rest.pop.replace(net=nets, whash=rest.pop.whash, cache=cache))

    one_seed = jax.eval_shape(init_one, jax.random.PRNGKey(0))
    layout = _OutLayout.of(jax.eval_shape(k.step, one_seed)[1])
    n_counts = len(step_counter_names(config))

    def advance(state, active, max_steps):
        # Steps of every seed (vmapped) in a device loop, until an active seed's trial ends or
        # its GA fires (the host's turn: SPEC's GA comes before the next step) or max_steps
        # (why: `Run.advance`). With several devices they stop together.
        def cond(c):
            return (c[0] < max_steps) & ~c[1]

        # The GA parents are picked once, after the loop, from the last step's draws (the
        # step where a GA fires is always the last): the same parents as `k.step`'s, without
        # two roulettes over the population at every step.
        def body(c):
            i, _, s, counts, _, _ = c
            s, out, draws = jax.vmap(k.step_deferred)(s)
            stop = jnp.any(active & (out.done | jnp.any(out.ga, axis=-1)))
            if n_devices > 1:
                stop = jax.lax.psum(stop.astype(jnp.int32), "seed") > 0
            counts = counts + _step_counts(out, active, config)
            return i + 1, stop, s, counts, out, draws

        n_local = active.shape[0]
        _, out0, draws0 = jax.eval_shape(jax.vmap(k.step_deferred), state)

        def zeros(tree):
            return jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), tree)

        init = (
            jnp.asarray(0, jnp.int32),
            jnp.asarray(False),
            state,
            jnp.zeros((n_local, n_counts), jnp.int32),
            zeros(out0),
            zeros(draws0),
        )
        steps, _, state, counts, out, draws = jax.lax.while_loop(cond, body, init)

        # The roulettes of a set are drawn only where some seed's GA fires on it (most calls
        # end at a trial's end with no GA event; the goal's set fires rarely): the host reads
        # parents nowhere else. Each set's draw has its own key, so the others are unchanged.
        def parents_of_set(j):
            draw = jax.tree.map(lambda a: a[:, j : j + 1], draws)
            return jax.lax.cond(
                jnp.any(out.ga[:, j]),
                jax.vmap(k.parents_of),
                lambda d: jnp.zeros(out.parents[:, j : j + 1].shape, out.parents.dtype),
                draw,
            )

        n_sets = out.ga.shape[1]
        parents = jnp.concatenate([parents_of_set(j) for j in range(n_sets)], axis=1)
        out = out.replace(parents=parents)
        return state, jax.vmap(layout.pack)(out), counts, steps

    jit = _per_seed(n_devices)
    return _Compiled(
        kernels=k,
        init=jit(jax.vmap(init_one)),
        advance=jit(
            advance,
            in_specs=(_SEED, _SEED, _SHARED),
            out_specs=(_SEED, _SEED, _SEED, _SHARED),
            donate_argnums=0,
        ),
        out_layout=layout,
        gather=jit(jax.vmap(gather_one)),
        insert=jit(jax.vmap(insert_one), donate_argnums=0),
        insert_at=jit(insert_at, donate_argnums=0),
        stats=jit(jax.vmap(lambda p: population_stats(p, config.net, k.n_inputs))),
        step_one=jax.jit(k.step),
        start_one=jax.jit(k.start_trial),
        plays={},
    )


def _build_play(k: xcsf.Kernels, record, max_steps: int):
    """The jitted `Run.play` of one record function: (one seed's state, key, mode) ->
    (records [max_steps, ...], steps). One trial in a device loop; rows past its end are zeros."""

    def play(s, key, mode):
        s = k.start_trial(s, key, mode)
        after, out = jax.eval_shape(k.step, s)
        try:
            shapes = jax.eval_shape(record, s, after, out)
        except TypeError as e:  # e.g. a value that is not an array
            raise ValueError(f"record(before, after, out) must return arrays: {e}") from e
        buf = jax.tree.map(lambda a: jnp.zeros((max_steps, *a.shape), a.dtype), shapes)

        def cond(c):
            return (c[0] < max_steps) & ~c[1]

        def body(c):
            i, _, s, buf = c
            s_next, out = k.step(s)
            row = record(s, s_next, out)
            buf = jax.tree.map(lambda b, r: b.at[i].set(r), buf, row)
            return i + 1, out.done, s_next, buf

        init = (jnp.asarray(0, jnp.int32), jnp.asarray(False), s, buf)
        n, _, _, buf = jax.lax.while_loop(cond, body, init)
        return buf, n

    return jax.jit(play)


#: Config fields `Run.load` may change on a saved run (they leave every state array's shape):
#: the first three replay a trained population under an ablation; theta_ga (inf: no GA), phi and
#: mu_max also branch a run from a snapshot under an intervention (`experiments.analysis.branch`).
REPLAY_FIELDS = ("tcs_membranes", "tcs_reselection", "timeout", "theta_ga", "phi", "mu_max")


def _check_replay_env(saved: str, env_name: str, params) -> None:
    """`ValueError` unless env_name is registered and takes the saved env's inputs, actions and
    params (`Run.load`'s `env_name`)."""
    if env_name not in envs.REGISTRY:
        raise ValueError(f"env_name {env_name!r} is not registered; known: {envs.known()}")
    old, new = envs.make(saved)[0], envs.make(env_name)[0]
    same = (old.obs_size, old.num_actions) == (new.obs_size, new.num_actions)
    if not same or not isinstance(params, type(new.default_params)):
        raise ValueError(
            f"env_name {env_name!r} must take {saved!r}'s {old.obs_size} inputs, "
            f"{old.num_actions} actions and {type(params).__name__}; it takes {new.obs_size} "
            f"inputs, {new.num_actions} actions and {type(new.default_params).__name__}"
        )


# What a checkpoint's unpickler may build: numpy/jax/flax objects, jaxlcs's and envs' dataclasses
# (with MJX's state dataclasses, in a Khepera run's env state) and a few builtin containers;
# anything else (os.system, say) is refused. Each entry names a package and everything under it.
_SAFE_MODULES = (
    "numpy",
    "jax",
    "jaxlib",
    "flax",
    "jaxlcs",
    "envs",
    "collections",
    "ml_dtypes",
    "mujoco.mjx",
)
_SAFE_BUILTINS = frozenset(
    "bool int float complex str bytes bytearray tuple list dict set frozenset slice range".split()
)


class _SafeUnpickler(pickle.Unpickler):
    def __init__(self, f, allow: tuple[str, ...] = ()):
        super().__init__(f)
        self.allow = _SAFE_MODULES + tuple(allow)

    def find_class(self, module: str, name: str):
        ok = (
            any(module == m or module.startswith(m + ".") for m in self.allow)
            or (module == "builtins" and name in _SAFE_BUILTINS)
            or (module, name)
            in {("copyreg", "_reconstructor"), ("_codecs", "encode"), ("types", "SimpleNamespace")}
        )
        if not ok:
            raise pickle.UnpicklingError(f"refusing to load {module}.{name}")
        return super().find_class(module, name)


def read_checkpoint(path: str | os.PathLike, allow: Sequence[str] = ()) -> dict:
    """The dict a `Run` checkpoint holds (`Run.save`), read without rebuilding the run. A missing
    file, one that is not such a checkpoint, a corrupt one, or one holding objects from modules
    other than numpy/jax/flax/jaxlcs/envs (and `allow`) raise ValueError naming the file."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"checkpoint {path} does not exist")
    try:
        with open(path, "rb") as f:
            blob = _SafeUnpickler(f, tuple(allow)).load()
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError,
            TypeError, ValueError, MemoryError) as e:  # fmt: skip
        raise ValueError(
            f"cannot read checkpoint {path}: it is corrupt, truncated or not a jaxlcs Run "
            f"checkpoint ({type(e).__name__}: {e}); rerun the experiment or restore the file"
        ) from None
    if not isinstance(blob, dict) or not {"curves", "seeds", "config"} <= set(blob):
        raise ValueError(f"{path} is not a jaxlcs.runner.Run checkpoint")
    return blob


class Run:
    """S seeds of one experiment (an environment and an `XCSFConfig`) run together.

    n_trials counts explore + exploit trials per seed (the paper's 20000); with probes each
    exploit trial is followed by a probe (SPEC 1.1), so a seed runs n_trials + n_trials // 2 trials.
    Curves of the population's structure are recorded every `record_every` explore + exploit trials
    and after the last one (so `final` is the final population's even when n_trials is not a
    multiple).

    With several devices (on CPU: `JAX_NUM_CPU_DEVICES=2` in the environment, one per core), the
    seeds are split over them (`devices`: how many; default the most that divides S), each
    running its share of the kernels; a seed's results do not depend on the split.

    `env_name` is a registered name (`envs.known()`), an env object of the `envs.base` contract or
    a gymnax environment (`resolve_env`); `env_params` default to the env's own. Runs on the same
    env object and config share their compiled kernels.
    """

    def __init__(
        self,
        env_name,
        config: XCSFConfig,
        seeds: Sequence[int],
        n_trials: int,
        record_every: int = 50,
        probes: bool = True,
        env_params=None,
        devices: int | None = None,
    ):
        if not isinstance(config, XCSFConfig):
            raise ValueError(f"config must be an XCSFConfig, got {type(config).__name__}")
        _malloc.tune()  # the step loop's temporaries from a kept heap (jaxlcs._malloc)
        self._device_args_cache = None  # (key, device arrays) of `_device_args`
        if len(seeds) < 1:
            raise ValueError("seeds must hold at least one seed")
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"seeds must be distinct, got {list(seeds)}")
        if not isinstance(n_trials, int) or n_trials < 2:
            raise ValueError(f"n_trials must be an integer >= 2, got {n_trials!r}")
        if not isinstance(record_every, int) or record_every < 1:
            raise ValueError(f"record_every must be an integer >= 1, got {record_every!r}")
        label, env, params = resolve_env(env_name, env_params)
        self.env = env
        # a registered name, or the label of an env object (its `name`, else its class's)
        self.env_name = label
        self.registered = isinstance(env_name, str)
        self.env_params = params
        self.trained_on = label  # `load` sets the saved env where env_name replaces it
        self.config = config
        self.seeds = [int(s) for s in seeds]
        self.n_trials = n_trials
        self.record_every = record_every
        self.devices = device_count(len(seeds), devices)
        fns = _compiled(env, config, probes, params, self.devices)
        self.kernels = fns.kernels
        self._init, self._advance, self._gather, self._insert, self._stats = (
            fns.init,
            fns.advance,
            fns.gather,
            fns.insert,
            fns.stats,
        )
        self._step_one, self._start_one = fns.step_one, fns.start_one
        self._plays = fns.plays
        self._out_layout = fns.out_layout
        self._insert_at = fns.insert_at
        # GA insertion: None picks per call (seed by seed when at most half of a device's seeds
        # have events); True / False force one way. The results are the same.
        self.insert_seed_by_seed: bool | None = None
        # Most steps `run` makes in one device call (`advance`); results do not depend on it.
        self.steps_per_call = 100
        self.probes = self.kernels.probes
        self.n_inputs = env.obs_size
        self.total_trials = n_trials + (n_trials // 2 if self.probes else 0)
        keys = jnp.stack([jax.random.PRNGKey(s) for s in self.seeds])
        self.state = self._init(keys)
        self.rngs = [_host_rng(s) for s in self.seeds]
        s_count = len(self.seeds)
        self.trials_done = np.zeros(s_count, np.int64)  # all trial types
        self.ee_done = np.zeros(s_count, np.int64)  # explore + exploit
        self.steps_taken = 0
        self._step_counter_names = step_counter_names(config)
        counter_names = ["ga_events", "growth_refused", "removal_refused"]
        counter_names += self._step_counter_names
        self.counters = {name: np.zeros(s_count, np.int64) for name in counter_names}
        # The drops per reason of each seed's trial so far (a trial's end is always the last
        # step of an `advance` call for its seed, so a call's counts belong to one trial).
        self._drop_columns = [self._step_counter_names.index(r) for r in tcs.DROPS if config.tcs]
        self.trial_drops = np.zeros((s_count, len(self._drop_columns)), np.int64)
        self.curves: list[dict[str, list]] = [
            {
                "explore_steps": [],
                "exploit_steps": [],
                "probe_steps": [],
                "probe_opt": [],
                "probe_optimal": [],
                # whether each trial ended at the goal (False: the trial cap ended it)
                **{f"{k}_goal": [] for k in ("explore", "exploit", "probe")},
                **(
                    {f"{k}_formations": [] for k in ("explore", "exploit", "probe")}
                    if config.tcs
                    else {}
                ),
                # under TCS, each trial's drops of the set in control per reason (tcs.DROPS):
                # its [M] formations are 1 + their sum
                **(
                    {f"{k}_{r}": [] for k in ("explore", "exploit", "probe") for r in tcs.DROPS}
                    if config.tcs
                    else {}
                ),
                "stats_trial": [],
                **{n: [] for n in STAT_NAMES},
            }
            for _ in self.seeds
        ]
        self.wall_time = 0.0

    # ---------------------------------------------------------------- stepping

    def _require_own_env(self, what: str) -> None:
        if self.trained_on != self.env_name:
            raise ValueError(
                f"cannot {what}: this run was trained on {self.trained_on!r} and loaded on "
                f"{self.env_name!r} (Run.load's env_name) to replay it: use play, play_trial or "
                f"play_steps; load it without env_name to continue or save it"
            )

    @property
    def finished(self) -> np.ndarray:
        return self.trials_done >= self.total_trials

    def step(self) -> np.ndarray:
        """Advance every seed by one environment step; returns the seeds whose trial just ended."""
        return self.advance(1)

    def advance(self, max_steps: int | None = None) -> np.ndarray:
        """Step every seed until an active seed's trial ends or its GA fires, or for `max_steps`
        steps (default `steps_per_call`), in one device call; then run the GA and record the
        ended trials. Returns the seeds whose trial just ended.

        The steps are those of `step()` one at a time (the host's work comes after the same
        steps), so the results do not depend on `max_steps`; only the host's overhead does: a
        call costs ~0.8 ms beyond its steps on this machine's CPU, about 3-8 steps at N = 300.
        """
        self._require_own_env("advance")
        max_steps = self.steps_per_call if max_steps is None else max_steps
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        active = ~self.finished
        self.state, packed, counts, n_steps = self._advance(
            self.state, *self._device_args(active, max_steps)
        )
        packed, counts, n_steps = jax.device_get((packed, counts, n_steps))
        out = self._out_layout.unpack(packed)
        self.steps_taken += int(n_steps)
        for j, name in enumerate(self._step_counter_names):
            self.counters[name] += counts[:, j]
        self.trial_drops += counts[:, self._drop_columns]
        events = out.ga & active[:, None]
        if events.any():
            self._run_ga(events, out.parents)
        ended = np.flatnonzero(out.done & active)
        if ended.size:
            self._record(ended, out)
        return ended

    def _device_args(self, active: np.ndarray, max_steps: int) -> tuple[jax.Array, jax.Array]:
        """`_advance`'s (active, max_steps) as device arrays, made again only when they change
        (two host-to-device transfers cost ~0.2 ms, at every call)."""
        key = (active.tobytes(), max_steps)
        cached = self._device_args_cache
        if cached is None or cached[0] != key:
            cached = (key, (jnp.asarray(active), jnp.asarray(max_steps, jnp.int32)))
            self._device_args_cache = cached
        return cached[1]

    def _run_ga(self, events: np.ndarray, parents: np.ndarray) -> None:
        """Host GA (SPEC 3.1-3.5 via `jaxlcs.ga.mutate`), then the device insertion: one call
        for every seed, or, when at most half of the seeds have events, one call per seed with
        events (with several devices, one such seed per device per call;
        `insert_seed_by_seed`)."""
        cfg = self.config
        rows = jax.device_get(self._gather(self.state.pop, jnp.asarray(parents)))
        t = np.asarray(jax.device_get(self.state.t))
        net = rows["net"]
        off_net = jax.tree.map(np.array, net)
        off_rates = np.array(rows["rates"])
        off_pred = np.array(rows["pred_w"])
        off_params = np.zeros(events.shape + (2, 4), np.float32)
        valid = np.zeros(events.shape + (2,), bool)
        for s, e in np.argwhere(events):
            self.counters["ga_events"][s] += 1
            pair = jax.tree.map(lambda a, s=s, e=e: a[s, e], net)
            for j in range(2):
                parent = ga.genome_from_rows(pair, rows["rates"][s, e], j)
                child, report = ga.mutate(self.rngs[s], parent, cfg, self.n_inputs)
                self.counters["growth_refused"][s] += report.growth_refused
                self.counters["removal_refused"][s] += report.removal_refused
                off_net.weights[s, e, j] = child.weights
                off_net.enabled[s, e, j] = child.enabled
                off_net.bias[s, e, j] = child.bias
                off_net.node_alive[s, e, j] = child.node_alive
                off_net.node_sign[s, e, j] = child.node_sign
                off_rates[s, e, j] = child.rates
                p = ga.offspring_params(
                    rows["error"][s, e, j],
                    rows["fitness"][s, e, j],
                    int(rows["num"][s, e, j]),
                    rows["as_size"][s, e, j],
                    float(t[s]),
                )
                off_params[s, e, j] = (p["error"], p["fitness"], p["as_size"], p["ts"])
                valid[s, e, j] = True
        rows = (off_net, off_rates, off_pred, off_params, valid)
        share = len(self.seeds) // self.devices
        with_events = np.flatnonzero(events.any(axis=1))
        queues = [with_events[with_events // share == d] for d in range(self.devices)]
        rounds = max(len(q) for q in queues)
        by_seed = self.insert_seed_by_seed
        if by_seed is None:
            # A seed's call costs about the same whatever S is (5 ms at N = 20000, 1.3-2.6 ms
            # at N = 2000), one call for all about S/2 of them at N = 20000 (each GA call timed
            # both ways from the same state; docs/benchmarks.md): seed by seed while at
            # most half of the seeds insert.
            by_seed = 2 * rounds <= share
        if not by_seed:
            self.state = self._insert(self.state, *rows)
            return
        # One seed per device per call: each device inserts for its next seed with events, or
        # for its first seed with every offspring invalid (which changes nothing) if it has none.
        for r in range(rounds):
            idle = np.array([r >= len(q) for q in queues])
            seeds = np.array([d * share if idle[d] else q[r] for d, q in enumerate(queues)])
            call_rows = jax.tree.map(lambda a, seeds=seeds: a[seeds], rows)
            call_rows[-1][idle] = False  # valid: an idle device's call inserts nothing
            local = (seeds % share).astype(np.int32)
            self.state = self._insert_at(self.state, local, *call_rows)

    def _record(self, ended: np.ndarray, out) -> None:
        stats = None
        for s in ended:
            c = self.curves[s]
            mode = int(out.mode[s])
            steps = int(out.steps[s])
            self.trials_done[s] += 1
            kind = _TRIAL_KIND[mode]
            if f"{kind}_goal" in c:  # checkpoints from before the goal curves resume without them
                c[f"{kind}_goal"].append(bool(out.goal[s]))
            if self.config.tcs:
                c[f"{kind}_formations"].append(int(out.formations[s]))
                for j, r in enumerate(tcs.DROPS):
                    if f"{kind}_{r}" in c:  # not in curves from before the drop curves
                        c[f"{kind}_{r}"].append(int(self.trial_drops[s, j]))
            self.trial_drops[s] = 0
            if mode == xcsf.PROBE:
                opt = int(out.opt[s])
                optimal = probe_optimal(
                    self.config, bool(out.goal[s]), steps, opt, int(out.formations[s])
                )
                c["probe_steps"].append(steps)
                c["probe_opt"].append(opt)
                c["probe_optimal"].append(optimal)
                continue
            c[f"{kind}_steps"].append(steps)
            self.ee_done[s] += 1
            if self.ee_done[s] % self.record_every == 0 or self.ee_done[s] == self.n_trials:
                if stats is None:
                    stats = jax.device_get(self._stats(self.state.pop))
                c["stats_trial"].append(int(self.ee_done[s]))
                for n in STAT_NAMES:
                    c[n].append(float(stats[n][s]))

    def run(
        self,
        progress: bool = True,
        checkpoint: str | os.PathLike | None = None,
        checkpoint_every: float = 300.0,
        desc: str | None = None,
        snapshot_every: int | None = None,
        snapshot_dir: str | os.PathLike | None = None,
        snapshot_name: str = "run",
    ) -> dict:
        """Step until every seed has run its trials; returns `results()`.

        With `checkpoint`, the run saves itself there every `checkpoint_every` seconds and at the
        end (resume with `Run.load`). Without a progress bar, each of those saves prints one
        line (trials done, wall time), so that a run in the background shows it is moving.

        With `snapshot_every` K (and `snapshot_dir`), the run also keeps a copy of itself at
        every K explore + exploit trials (probes not counted),
        `<snapshot_dir>/<snapshot_name>.trial<N>.ckpt`, saved when the slowest seed has finished
        trial N (so with one seed, the population right after trial N, before its probe; with
        several, the others may be a few trials on). Each is a checkpoint like
        `checkpoint`'s: `Run.load` it to look inside or replay the population of that point
        (`experiments.analysis.khepera_policy`, `experiments.analysis.inspect_population`). A
        resumed run saves the snapshots it has not passed yet. Saving changes nothing in the run.
        """
        if snapshot_every is not None:
            if not isinstance(snapshot_every, int | np.integer) or snapshot_every < 1:
                raise ValueError(
                    f"snapshot_every must be an integer >= 1 (trials), got {snapshot_every!r}"
                )
            if snapshot_dir is None:
                raise ValueError("snapshot_every needs snapshot_dir, the folder of the snapshots")
            os.makedirs(snapshot_dir, exist_ok=True)
        start = time.perf_counter()
        last_save = start
        total = self.total_trials * len(self.seeds)
        label = desc or f"{self.config.net} {self.env_name}"

        def done() -> int:
            return int(np.minimum(self.trials_done, self.total_trials).sum())

        def slowest() -> int:  # explore + exploit trials (SPEC 1.1), not probes
            return int(self.ee_done.min())

        def bank_wall_time() -> float:
            """Add the time since `start` to `wall_time` before a save (which records it)."""
            nonlocal start
            now = time.perf_counter()
            self.wall_time += now - start
            start = now
            return now

        # The next snapshot: the first multiple of K past the trials the slowest seed has done.
        next_snapshot = None
        if snapshot_every is not None:
            next_snapshot = (slowest() // snapshot_every + 1) * snapshot_every

        bar = tqdm(
            total=total,
            initial=done(),
            disable=not progress,
            desc=label,
            unit="trial",
        )
        while not self.finished.all():
            ended = self.advance()
            if ended.size:
                bar.update(ended.size)
                if next_snapshot is not None and slowest() >= next_snapshot:
                    bank_wall_time()
                    trials = slowest() // snapshot_every * snapshot_every
                    path = os.path.join(snapshot_dir, f"{snapshot_name}.trial{trials}.ckpt")
                    self.save(path)
                    next_snapshot = trials + snapshot_every
                    if not progress:
                        print(f"{label}: {trials} trials, snapshot {path}", flush=True)
            if checkpoint is not None and time.perf_counter() - last_save > checkpoint_every:
                last_save = bank_wall_time()
                self.save(checkpoint)
                if not progress:
                    print(
                        f"{label}: {done()} of {total} trials, {self.wall_time:.0f} s; "
                        f"checkpoint saved",
                        flush=True,
                    )
        bar.close()
        bank_wall_time()
        if checkpoint is not None:
            self.save(checkpoint)
        return self.results()

    def play_trial(self, seed_index: int = 0, key: int = 0, mode: int = xcsf.EXPLOIT):
        """One trial of `mode` (exploit: greedy actions; PROBE from the probe start) on a copy of a
        seed's state, whose updates are discarded with the copy. Yields (state, out) per step:
        the one-seed state before the step and the step's `StepOut`, until the trial ends. The
        host GA does not run on the copy (`play_steps` also yields the state after each step)."""
        for before, _, out in self.play_steps(seed_index, key, mode):
            yield before, out

    def _one_seed(self, seed_index: int):
        """A copy of one seed's state (no seed axis)."""
        n = len(self.seeds)
        if not isinstance(seed_index, int | np.integer) or not 0 <= seed_index < n:
            raise ValueError(f"seed_index must be an integer in [0, {n - 1}], got {seed_index!r}")
        return jax.tree.map(lambda a: a[seed_index], self.state)

    def play(self, record, seed_index: int = 0, key: int = 0, mode: int = xcsf.EXPLOIT):
        """The trial of `play_trial`, run in one device call: returns what `record` picks from
        each step, stacked over the trial's steps (numpy, [T, ...]).

        `record(before, after, out)` is a jittable function of one step (the one-seed states
        before and after it, and its `StepOut`) returning arrays; after the trial's last step,
        `after` is the next trial's start, as in `play_steps`. It is compiled once per function
        object, so pass a module-level function, not a fresh lambda per call. The device holds
        `env_params.max_steps` rows of what it returns (10000 for Khepera), so record a few
        values per step, not the population. The rows equal those `play_steps` gives one step at
        a time."""
        if not callable(record):
            raise ValueError(
                f"record must be a function (before, after, out) -> arrays, got "
                f"{type(record).__name__}"
            )
        s = self._one_seed(seed_index)
        if record not in self._plays:
            self._plays[record] = _build_play(self.kernels, record, int(self.env_params.max_steps))
        buf, n = jax.device_get(
            self._plays[record](s, jax.random.PRNGKey(key), jnp.asarray(mode, jnp.int32))
        )
        return jax.tree.map(lambda a: np.asarray(a[: int(n)]), buf)

    def play_steps(self, seed_index: int = 0, key: int = 0, mode: int = xcsf.EXPLOIT):
        """As `play_trial`, yielding (state before, state after, out) per step; the state after
        is the one to look up the classifiers `out.parents` indexes (covering included). After
        the trial's last step it is the next trial's start (`_end_trial`), population kept."""
        s = self._one_seed(seed_index)
        s = self._start_one(s, jax.random.PRNGKey(key), jnp.asarray(mode, jnp.int32))
        for _ in range(int(self.env_params.max_steps)):
            s_next, out = self._step_one(s)
            yield s, s_next, out
            if bool(out.done):
                return
            s = s_next

    # ---------------------------------------------------------------- results

    def results(self) -> dict:
        """Per-seed curves (numpy arrays), time to stability, final structure and counters.

        time_to_stability / stabilised: by `metrics.DEFAULT_PROBE_RULE` (at most n* of the
        unjittered probe start); time_to_stability_<rule> / stabilised_<rule>: by each rule of
        `metrics.PROBE_RULES`, the default's included (`probe_rules`). The top level's
        "probe_rule" names the default and "unjittered_opt" its bound (None without probes). The
        recorded `probe_optimal` curve is the exact rule's. Counted over explore + exploit trials.
        """
        n_probe = min(len(c["probe_optimal"]) for c in self.curves)
        by_rule = {}
        n_star = None
        if self.probes:
            n_star = unjittered_probe_optimum(self.kernels.env, self.env_params)
            rows = [probe_rules(c, self.config, n_star) for c in self.curves]
            for rule in metrics.PROBE_RULES:
                optimal = np.array([r[rule][:n_probe] for r in rows], bool).reshape(len(rows), -1)
                by_rule[rule] = metrics.time_to_stability(optimal)
        default = metrics.DEFAULT_PROBE_RULE

        def stability(i: int, rule: str) -> dict:
            tts, stable = by_rule[rule] if by_rule else (None, None)
            return {
                "time_to_stability": int(tts[i]) if self.probes else -1,
                "stabilised": bool(stable[i]) if self.probes else False,
            }

        per_seed = []
        for i, c in enumerate(self.curves):
            final = {n: (c[n][-1] if c[n] else float("nan")) for n in STAT_NAMES}
            per_seed.append(
                {
                    "seed": self.seeds[i],
                    "curves": {k: np.asarray(v) for k, v in c.items()},
                    "final": final,
                    **stability(i, default),
                    **{
                        f"{k}_{rule}": v
                        for rule in metrics.PROBE_RULES
                        for k, v in stability(i, rule).items()
                    },
                    **{k: int(v[i]) for k, v in self.counters.items()},
                }
            )
        return {
            "env": self.env_name,
            "env_params": dataclasses.asdict(self.env_params),
            "config": dataclasses.asdict(self.config),
            "n_trials": self.n_trials,
            "record_every": self.record_every,
            "probes": self.probes,
            "probe_rule": default,
            "unjittered_opt": n_star,
            "steps_taken": self.steps_taken,
            "wall_time": self.wall_time,
            "seeds": per_seed,
        }

    # ---------------------------------------------------------------- checkpoints

    def save(self, path: str | os.PathLike) -> None:
        """Write the full run state (device state, host RNGs, curves) atomically to `path`."""
        self._require_own_env("save")
        blob = {
            "version": CHECKPOINT_VERSION,
            "env": self.env_name,
            "registered": self.registered,
            "config": self.config,
            "seeds": self.seeds,
            "n_trials": self.n_trials,
            "record_every": self.record_every,
            "probes": self.probes,
            "env_params": self.env_params,
            "state": jax.device_get(self.state),
            "rngs": [r.bit_generator.state for r in self.rngs],
            "trials_done": self.trials_done,
            "ee_done": self.ee_done,
            "steps_taken": self.steps_taken,
            "counters": self.counters,
            "trial_drops": self.trial_drops,
            "curves": self.curves,
            "wall_time": self.wall_time,
        }
        path = os.fspath(path)
        tmp = path + ".tmp"
        with open(tmp, "wb") as f:
            pickle.dump(blob, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        config_changes: dict | None = None,
        env_name: str | None = None,
        env=None,
    ) -> Run:
        """Rebuild a run saved by `save`; continuing it gives the uninterrupted run's results.

        `config_changes` replaces fields of the saved config, to replay a trained population
        under an ablation (e.g. {"tcs_membranes": "reset"}); only `REPLAY_FIELDS`, which leave
        the state's shapes as saved, may change. `env_name` puts the population in another
        registered env with the same inputs, actions and params class (e.g. "khepera-bump-tracked"
        for "khepera", whose state also tracks the bumpers); trials start afresh there, so it can
        only replay (`play`, `play_trial`, `play_steps`; `advance` and `save` refuse;
        `trained_on` keeps the saved env's name). Continuing a run with config_changes is no
        longer the saved run's continuation.

        A run on an env object (not a registered name) is loaded with `env`, the same object or
        an equivalent one. A file that is not a checkpoint, or a corrupt one, raises ValueError;
        the unpickler only builds numpy, jax, flax and jaxlcs/envs objects."""
        allow = () if env is None else (type(env).__module__, type(env.default_params).__module__)
        blob = read_checkpoint(path, allow)
        if blob.get("version") != CHECKPOINT_VERSION:
            raise ValueError(
                f"checkpoint {path} has version {blob.get('version')!r}, this jaxlcs reads "
                f"{CHECKPOINT_VERSION}: rerun the experiment"
            )
        trained_on = blob["env"]
        if env is not None:
            blob["env"] = env
        elif not blob.get("registered", True):
            raise ValueError(
                f"checkpoint {path} is of a run on an env object ({trained_on!r}), not a "
                "registered name: pass that env as Run.load(path, env=...)"
            )
        if env_name is not None and env_name != trained_on:
            _check_replay_env(trained_on, env_name, blob["env_params"])
            blob["env"] = env_name
        config = blob["config"]
        if config_changes:
            bad = sorted(set(config_changes) - set(REPLAY_FIELDS))
            if bad:
                raise ValueError(
                    f"config_changes may set only {', '.join(REPLAY_FIELDS)} (fields that keep "
                    f"the saved state's shapes), got {', '.join(bad)}"
                )
            config = dataclasses.replace(config, **config_changes)
        run = cls(
            blob["env"],
            config,
            blob["seeds"],
            blob["n_trials"],
            record_every=blob["record_every"],
            probes=blob["probes"],
            env_params=blob["env_params"],
        )
        run.state = jax.tree.map(jnp.asarray, blob["state"])
        run.trained_on = trained_on
        for r, st in zip(run.rngs, blob["rngs"], strict=True):
            r.bit_generator.state = st
        run.trials_done = blob["trials_done"]
        run.ee_done = blob["ee_done"]
        run.steps_taken = blob["steps_taken"]
        run.counters = blob["counters"]
        run.curves = blob["curves"]
        run.trial_drops = blob["trial_drops"]
        run.wall_time = blob["wall_time"]
        return run
