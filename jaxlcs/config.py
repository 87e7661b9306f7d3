"""Validated learner configuration. Defaults are the paper's (SPEC §0); `[A]` choices are fields.

Host side only: a frozen dataclass of python scalars, checked once in `__post_init__`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

NET_KINDS = ("snn", "mlp")
MUTATION_DISTRIBUTIONS = ("uniform", "normal")
MUTATION_SCALES = ("fixed", "mu")
ERROR_ORDERS = ("after_prediction", "before_prediction")
TCS_TIME_BASES = ("formations", "steps")
MERGE_ON = ("network", "genome")
CONNECTION_SELECTION = ("per_link", "per_network")
TCS_MEMBRANES = ("persist", "reset")
TCS_RESELECTIONS = ("action", "member")
SNN_INPUTS = ("neurons", "current")
SNN_KERNELS = ("auto", "native", "xla")
EXPLORE_SELECTIONS = ("roulette", "uniform")
GA_CLOCKS = ("all", "explore")


def _check_range(name: str, value, lo, hi, lo_open=False, hi_open=False) -> None:
    """Raise ValueError naming `name` unless lo <= value <= hi (open ends as flagged)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        raise ValueError(f"{name} must be a number, got {value!r}")
    bad_lo = value <= lo if lo_open else value < lo
    bad_hi = value >= hi if hi_open else value > hi
    if bad_lo or bad_hi:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ValueError(f"{name} must be in {left}{lo}, {hi}{right}, got {value!r}")


def _check_choice(name: str, value, allowed: tuple[str, ...]) -> None:
    """Raise ValueError naming `name` unless value is one of `allowed`."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


def _check_int(name: str, value, lo: int, hi: float = math.inf) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    _check_range(name, value, lo, hi)


@dataclass(frozen=True)
class XCSFConfig:
    """Parameters of N-XCSF (SPEC §0-§3) and of TCS (SPEC §4).

    Network sizes: `max_hidden` pads every classifier's hidden layer; growth past it is refused.
    """

    net: str = "snn"
    N: int = 20000
    beta: float = 0.2
    eps0: float = 0.005
    # SPEC 8.1: eps0 = 0.005 read relative to the reward range (eps0_abs = eps0 * reward_scale).
    eps0_relative: bool = True
    reward_scale: float = 1000.0
    alpha: float = 0.1
    nu: float = 5.0
    delta: float = 0.1
    theta_ga: float = 50.0
    theta_del: float = 50.0
    x0: float = 1.0
    eta: float = 0.2
    gamma: float = 0.95
    fitness_init: float = 0.01
    error_init: float = 0.0
    # SNN (SPEC 2.4-2.5)
    snn_a: float = 0.3
    snn_b: float = 0.05
    snn_c: float = 0.0
    snn_c_ini: float = 0.5
    snn_mthresh: float = 1.0
    window: int = 5
    high_spikes: int = 3
    # SPEC 2.4: each input is the current of a LIF input neuron whose spikes drive the hidden
    # layer ("neurons", the paper). From fresh membranes that neuron gives one spike train for
    # every input in [0.225, 0.701): five trains cover [0, 1]. "current" feeds the input values
    # to the hidden neurons as currents (weighted by the input links, every sub-step) and leaves
    # the input membranes unused: an ablation, to measure what that quantisation costs.
    snn_input: str = "neurons"
    # Which code runs the LIF population kernel (jaxlcs.native): "auto" the native CPU kernel
    # where it builds (else XLA's, with a warning), "native" it or an error, "xla" XLA's. The
    # results are equal bit for bit; only the speed differs.
    snn_kernel: str = "auto"
    # Threads the native kernel may use on a large population (chunks of 1024 classifiers): 0 =
    # as many as XLA's CPU thread pool has (one per core), 1 = one. The results do not depend on
    # it (each classifier is computed alone).
    snn_kernel_threads: int = 0
    # Which code runs the set updates (xcsf.update_set: NLMS, error, action-set size, fitness):
    # "auto" the native CPU kernel (jaxlcs.native) where it builds, which computes only the
    # set's members, else XLA's elementwise update over every row; "native"; "xla". The same
    # results bit for bit.
    update_kernel: str = "auto"
    # The step evaluates the networks from a per-classifier cache filled at birth
    # (Population.cache): fresh-membrane spiking classifiers (no TCS) by pattern tables
    # (jaxlcs.patterns), the MLP from its enabled weights. The same results bit for bit as
    # evaluating every genome each step, which False does.
    eval_cache: bool = True
    # Topology (SPEC 2.1, 2.8, 3.4)
    initial_hidden: int = 1
    max_hidden: int = 16
    birth_link_p: float = 1.0
    new_link_p: float = 0.5
    # Self-adaptation (SPEC 2.8, 3.2): initial (mu, psi, omega, tau) ~ U(0, rate_init_max[i]]
    rate_init_max: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    rate_min: float = 0.0005
    # An ablation, not a reading of the paper (SPEC 3.2 clamps every rate to [rate_min, 1]): the
    # ceiling of mu at birth and after each self-adaptation step, to measure what a rising
    # mutation rate does. 1 (the default) is SPEC 3.2's clamp.
    mu_max: float = 1.0
    # Weight mutation (SPEC 3.3 [A])
    mutation_size: float = 0.1
    mutation_distribution: str = "uniform"
    # "fixed": the step's scale s is mutation_size; "mu": s is the offspring's own mu, the reading
    # of [P]'s "mutates itself by this value" that [XF] layer_mutate_weights uses (N(0, mu)).
    mutation_scale: str = "fixed"
    # Macroclassifiers (SPEC 1.15, 3.6 [A]): "network" merges an offspring whose network equals an
    # existing one (3.3-3.5 left it unchanged); "genome" also requires equal rates, which 3.2's
    # continuous self-adaptation almost never leaves equal, so merging all but stops.
    merge_on: str = "network"
    # Connection selection (SPEC 3.5 [A]): "per_link" flips each live legal link with probability
    # tau; "per_network" flips one uniformly chosen live legal link with probability tau.
    connection_selection: str = "per_link"
    # Explore action selection of the multistep loop (SPEC 1.6): "roulette" (the default) on
    # max(PA, 0) over the actions with advocates in [M], as [P] Sect. 6 sets its experiments'
    # exploration mode ("roulette wheel action selection"); "uniform" picks uniformly among
    # them (every action once covering has filled [M]): Butz & Wilson's and xcsf's
    # pa_rand_action, [P]'s "random during an explore trial" of traditional XCSF
    # (docs/readings.md). TCS always explores by the roulette.
    explore_selection: str = "roulette"
    # The GA clock t (SPEC 1.12 [A]): "all" ticks on every set update, exploit trials' included;
    # "explore" only on explore trials' updates, as xcsf, whose clock is the count of its EA
    # calls (one per explore update).
    ga_clock: str = "all"
    # Order of the error update (SPEC 1.9 [A]): "after_prediction" (the default) moves the NLMS
    # weights first and measures the error against the updated prediction, as [BW]'s algorithmic
    # description; "before_prediction" measures it against the prediction before the update,
    # as xcsf's cl_update (error, set size, then prediction).
    error_order: str = "after_prediction"
    # Covering (SPEC 1.3)
    cover_batch: int = 256
    cover_max_tries: int = 1_000_000
    # TCS (SPEC §4, 8.2)
    tcs: bool = False
    phi: float = 0.45
    rho: float = 0.005
    timeout: int = 20
    tcs_time_base: str = "formations"
    # SPEC 2.7: under TCS membranes persist within a trial ("persist", the paper). "reset" gives
    # every evaluation fresh membranes as without TCS: an ablation, not a reading of the paper,
    # to measure what the carried spiking state does (no effect on the MLP, nor without TCS,
    # where every evaluation starts fresh anyway).
    tcs_membranes: str = "persist"
    # SPEC 4.8: a continuing set's action is re-selected on the per-action fitness-weighted
    # predictions ("action", the paper). "member" explores by a roulette over the members on
    # F * max(p, 0) instead, so an action's chance grows with its advocates: an ablation, to
    # measure what weighing actions rather than members does to the surviving networks.
    tcs_reselection: str = "action"

    def __post_init__(self) -> None:
        _check_choice("net", self.net, NET_KINDS)
        _check_int("N", self.N, 1)
        _check_range("beta", self.beta, 0.0, 1.0, lo_open=True)
        _check_range("eps0", self.eps0, 0.0, math.inf, lo_open=True)
        _check_range("reward_scale", self.reward_scale, 0.0, math.inf, lo_open=True)
        _check_range("alpha", self.alpha, 0.0, 1.0, lo_open=True)
        _check_range("nu", self.nu, 0.0, math.inf, lo_open=True)
        _check_range("delta", self.delta, 0.0, 1.0)
        _check_range("theta_ga", self.theta_ga, 0.0, math.inf)
        _check_range("theta_del", self.theta_del, 0.0, math.inf)
        _check_range("x0", self.x0, 0.0, math.inf, lo_open=True)
        _check_range("eta", self.eta, 0.0, 1.0, lo_open=True)
        _check_range("gamma", self.gamma, 0.0, 1.0)
        _check_range("fitness_init", self.fitness_init, 0.0, math.inf, lo_open=True)
        _check_range("error_init", self.error_init, 0.0, math.inf)
        _check_range("snn_a", self.snn_a, -math.inf, math.inf)
        _check_range("snn_b", self.snn_b, 0.0, 1.0)
        _check_range("snn_c", self.snn_c, 0.0, math.inf)
        _check_range("snn_c_ini", self.snn_c_ini, 0.0, math.inf)
        _check_range("snn_mthresh", self.snn_mthresh, 0.0, math.inf, lo_open=True)
        _check_int("window", self.window, 1, 64)
        _check_int("high_spikes", self.high_spikes, 1, self.window)
        _check_choice("snn_input", self.snn_input, SNN_INPUTS)
        _check_choice("snn_kernel", self.snn_kernel, SNN_KERNELS)
        _check_choice("update_kernel", self.update_kernel, SNN_KERNELS)
        _check_int("snn_kernel_threads", self.snn_kernel_threads, 0, 1024)
        if not isinstance(self.eval_cache, bool):
            raise ValueError(f"eval_cache must be a bool, got {self.eval_cache!r}")
        _check_int("max_hidden", self.max_hidden, 1, 256)
        _check_int("initial_hidden", self.initial_hidden, 1, self.max_hidden)
        _check_range("birth_link_p", self.birth_link_p, 0.0, 1.0)
        _check_range("new_link_p", self.new_link_p, 0.0, 1.0)
        if len(self.rate_init_max) != 4:
            raise ValueError("rate_init_max must hold 4 values (mu, psi, omega, tau)")
        for name, v in zip(("mu", "psi", "omega", "tau"), self.rate_init_max, strict=True):
            _check_range(f"rate_init_max[{name}]", v, 0.0, 1.0, lo_open=True)
        _check_range("rate_min", self.rate_min, 0.0, 1.0, lo_open=True)
        _check_range("mu_max", self.mu_max, self.rate_min, 1.0)
        _check_range("mutation_size", self.mutation_size, 0.0, 2.0)
        _check_choice("mutation_distribution", self.mutation_distribution, MUTATION_DISTRIBUTIONS)
        _check_choice("mutation_scale", self.mutation_scale, MUTATION_SCALES)
        _check_choice("error_order", self.error_order, ERROR_ORDERS)
        _check_choice("merge_on", self.merge_on, MERGE_ON)
        _check_choice("connection_selection", self.connection_selection, CONNECTION_SELECTION)
        _check_choice("explore_selection", self.explore_selection, EXPLORE_SELECTIONS)
        _check_choice("ga_clock", self.ga_clock, GA_CLOCKS)
        _check_int("cover_batch", self.cover_batch, 1, 1 << 16)
        _check_int("cover_max_tries", self.cover_max_tries, 1)
        _check_range("phi", self.phi, 0.0, math.inf)
        _check_range("rho", self.rho, 0.0, math.inf)
        _check_int("timeout", self.timeout, 1)
        _check_choice("tcs_time_base", self.tcs_time_base, TCS_TIME_BASES)
        _check_choice("tcs_membranes", self.tcs_membranes, TCS_MEMBRANES)
        _check_choice("tcs_reselection", self.tcs_reselection, TCS_RESELECTIONS)

    @property
    def eps0_abs(self) -> float:
        """Absolute accuracy threshold (SPEC 8.1)."""
        return self.eps0 * self.reward_scale if self.eps0_relative else self.eps0

    @property
    def n_outputs(self) -> int:
        """out1, out2 and the don't-match neuron (SPEC 2.1)."""
        return 3

    def replace(self, **changes) -> XCSFConfig:
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, fields: dict) -> XCSFConfig:
        """A config from `dataclasses.asdict` output read back from JSON (a summary.json's
        "config"): lists become tuples, fields it lacks take their defaults, and an unknown
        field raises ValueError naming it."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(fields) - known)
        if unknown:
            raise ValueError(f"unknown XCSFConfig field(s) {unknown}; known: {sorted(known)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
