"""Stability (SPEC 5.2) and the statistics of the paper's tables.

Trial layout (SPEC 1.1, 6.2): explore and exploit trials alternate, explore first, and every exploit
trial is followed by a probe trial from (0.25, 0.25). Counting explore + exploit trials from 0:

    trial:  0        1              2        3              4 ...
            explore  exploit+probe0 explore  exploit+probe1 explore ...

so probe k (0-based) follows exploit trial ``2k + 1`` (`probe_trial_index`). The time to stability
is the trial index that opens the first run of `window` consecutive optimal probes, i.e. the exploit
trial whose probe starts the streak. SPEC 5.2 ties this down: counting over explore + exploit trials
(the MLP's 11453.5 exceeds the 10,000 exploit trials) and timing the streak's start, not its end
(Q-learning's 82.6 is below the 100 trials that a 50-probe streak spans). `count="explore"` counts
explore trials only instead: probe k follows explore trial ``k`` (0-based), so the index is ``k``,
(t - 1) / 2 of the default's t. It is the Q-learner's other reading (docs/readings.md): under its
default reading only explore trials learn.

Which probes are optimal (`probe_is_optimal`, SPEC 5.2), two rules (`PROBE_RULES`):

- "unjittered" (the default, `DEFAULT_PROBE_RULE`): the probe reached the goal in at most n* moves
  of the unjittered probe start (29 at step 0.05, `envs.gridworld.optimal_steps(PROBE_START, ..)`),
  the reading that gives the Q-learner's 82.6 (SPEC 5.2 revised, docs/readings.md);
- "exact": it reached the goal in exactly n* = `opt` moves of its own jittered start. This is the
  rule of the runner's recorded `probe_optimal` curve (`runner.probe_optimal`).

`time_to_stability` runs on numpy arrays (host) and on jax arrays (device, jit/vmap-safe); the
summary and t-test helpers are host side and turn unstabilised seeds into explicit counts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from jaxlcs import tcs

STABILITY_WINDOW = 50  # consecutive optimal probes that make a run stable (SPEC 5.2)


STABILITY_COUNTS = ("all", "explore")  # trials a time to stability counts (module docstring)
PROBE_RULES = ("unjittered", "exact")  # when a probe's moves are optimal (module docstring)
DEFAULT_PROBE_RULE = "unjittered"


def _check_choice(name: str, value, allowed: tuple[str, ...]) -> None:
    """Raise ValueError naming `name` and the allowed values unless value is one of them."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


def probe_trial_index(k, count: str = "all"):
    """Trial index (0-based) of the trial that probe `k` follows, counted as `count` says.

    Works elementwise on ints, numpy and jax arrays: ``2k + 1`` over explore + exploit trials
    (count="all"), ``k`` over explore trials only (count="explore"; module docstring).
    """
    _check_choice("count", count, STABILITY_COUNTS)
    return 2 * k + 1 if count == "all" else k


def first_streak(optimal, window: int = STABILITY_WINDOW):
    """Probe index opening the first run of `window` consecutive True values along the last axis.

    optimal: [..., K] bool (numpy or jax). Returns ([...] int32 probe index, -1 where there is no
    such run; [...] bool found). numpy in, numpy out; jax in, jax out.
    """
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    xp = jnp if isinstance(optimal, jax.Array) else np
    hits = xp.asarray(optimal).astype(xp.int32)
    n = hits.shape[-1]
    if n < window:
        shape = hits.shape[:-1]
        return xp.full(shape, -1, dtype=xp.int32), xp.zeros(shape, dtype=bool)
    # Window sums from a zero-padded cumulative sum: run[j] counts the Trues in [j, j + window).
    pad = [(0, 0)] * (hits.ndim - 1) + [(1, 0)]
    csum = xp.cumsum(xp.pad(hits, pad), axis=-1)
    full = (csum[..., window:] - csum[..., : n - window + 1]) == window
    found = full.any(axis=-1)
    start = xp.where(found, xp.argmax(full, axis=-1), -1).astype(xp.int32)
    return start, found


def time_to_stability(optimal, window: int = STABILITY_WINDOW, count: str = "all"):
    """Time to stability per SPEC 5.2, counted over explore + exploit trials (count="all") or over
    explore trials only (count="explore"; `probe_trial_index`).

    optimal: [..., K] bool, probe k optimal (`probe_is_optimal`).
    Returns ([...] int32 trial index opening the first `window`-probe streak, -1 where the run never
    stabilised; [...] bool stabilised). numpy in, numpy out; jax in, jax out.
    """
    _check_choice("count", count, STABILITY_COUNTS)
    start, found = first_streak(optimal, window)
    xp = jnp if isinstance(start, jax.Array) else np
    return xp.where(found, probe_trial_index(start, count), -1).astype(xp.int32), found


def longest_streak(optimal) -> np.ndarray:
    """[S, K] bool -> [S] int: the longest run of consecutive True per row."""
    rows = np.asarray(optimal, bool)
    if rows.ndim != 2:
        raise ValueError(f"optimal must be [seeds, probes], got shape {rows.shape}")
    out = np.zeros(rows.shape[0], int)
    for s, row in enumerate(rows):
        run = 0
        for v in row:
            run = run + 1 if v else 0
            out[s] = max(out[s], run)
    return out


PROBE_CRITERIA = ("moves", "formations")
# The probe curves `optimal_probes` reads (checkpoints from before probe_goal lack one); a run
# without TCS has no probe_formations.
PROBE_CURVES = ("probe_steps", "probe_opt", "probe_goal", "probe_formations")


def probe_is_optimal(
    goal,
    steps,
    opt,
    formations,
    timeout: int | None,
    criterion="moves",
    rule: str = DEFAULT_PROBE_RULE,
    unjittered_opt=None,
):
    """Elementwise (scalars or numpy arrays): whether probes count as optimal, SPEC 5.2.

    The moves, by `rule` (module docstring): "unjittered", at the goal in at most `unjittered_opt`
    moves (n* of the unjittered probe start; required by this rule); "exact", at the goal in
    exactly n* = `opt` moves (the jittered start's).

    timeout None (not TCS): the moves alone. Under TCS, either reading of SPEC 5.2 [A]:

    - "moves": the moves, by `rule`, and the fewest [M] formations, ceil(n* / timeout) with the
      jittered start's n* = `opt`; with rule="exact" this is the run's own `probe_optimal` curve
      (`runner.probe_optimal`);
    - "formations": reached the goal in the fewest [M] formations, ceil(n* / timeout), however
      many moves, so under either rule. The paper calls a run stable after 50 probes with "an
      optimal steps-to-goal value", and under TCS its steps-to-goal counts [M] formations (SPEC
      4.10)."""
    _check_choice("criterion", criterion, PROBE_CRITERIA)
    _check_choice("rule", rule, PROBE_RULES)
    opt = np.asarray(opt, int)
    optimal = np.asarray(goal, bool)
    if timeout is not None:
        optimal = optimal & (np.asarray(formations, int) == tcs.optimal_formations(opt, timeout))
    elif criterion != "moves":
        raise ValueError(f"criterion {criterion!r} needs a TCS timeout (formations)")
    if criterion == "moves":
        steps = np.asarray(steps, int)
        if rule == "exact":
            optimal = optimal & (steps == opt)
        elif unjittered_opt is None:
            raise ValueError("rule 'unjittered' needs unjittered_opt, n* of the unjittered start")
        else:
            optimal = optimal & (steps <= np.asarray(unjittered_opt, int))
    return optimal


def optimal_probes(
    curves: dict,
    timeout: int | None,
    criterion: str = "moves",
    rule: str = DEFAULT_PROBE_RULE,
    unjittered_opt=None,
) -> np.ndarray:
    """[K] bool: which of a seed's probes were optimal, from its probe curves (`probe_steps`,
    `probe_opt`, `probe_goal`, and under TCS `probe_formations`), by `probe_is_optimal`.

    timeout: the TCS timeout, None for a run without TCS (which records no probe_formations)."""
    needed = PROBE_CURVES if timeout is not None else PROBE_CURVES[:3]
    missing = [k for k in needed if k not in curves]
    if missing:
        raise ValueError(f"the curves lack {missing} (a run with probes records them)")
    return probe_is_optimal(
        curves["probe_goal"],
        curves["probe_steps"],
        curves["probe_opt"],
        curves.get("probe_formations"),
        timeout,
        criterion,
        rule,
        unjittered_opt,
    )


def final_mean(curves) -> np.ndarray:
    """[S, T] per-trial values -> [S] the mean of each seed's last 10% of trials (at least one):
    the paper's "final" figure, as the tables compute it."""
    a = np.asarray(curves, float)
    k = max(1, a.shape[1] // 10)
    return a[:, -k:].mean(axis=1)


def stabilised_text(n_stable: int, n_seeds: int) -> str:
    """The table's wording for how many seeds count toward a stability mean."""
    return f"{n_stable} of {n_seeds} seeds stabilised"


def _valid_values(values, valid) -> tuple[np.ndarray, np.ndarray]:
    """Host side: values [S] as float64 and the mask [S] of finite entries that `valid` keeps."""
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    keep = np.isfinite(arr)
    if valid is not None:
        keep &= np.asarray(valid, dtype=bool).reshape(-1)
    return arr, keep


def _json_float(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def summarise(values: Sequence[float] | np.ndarray, valid=None) -> dict:
    """Host side: JSON-ready mean and std over the kept seeds.

    values: [S] per-seed numbers; valid: optional [S] bool (e.g. `stabilised`). A seed is kept if it
    is finite and valid. Returns dict(mean, std, values, n, n_seeds): `values` lists every seed with
    None for the dropped ones, `n` counts the kept seeds, `std` is the sample std (ddof=1), and
    mean/std are None when too few seeds are kept (0, or 1 for std).
    """
    arr, keep = _valid_values(values, valid)
    kept = arr[keep]
    mean = float(kept.mean()) if kept.size else math.nan
    std = float(kept.std(ddof=1)) if kept.size > 1 else math.nan
    return {
        "mean": _json_float(mean),
        "std": _json_float(std),
        "values": [float(v) if k else None for v, k in zip(arr, keep, strict=True)],
        "n": int(kept.size),
        "n_seeds": int(arr.size),
    }


def ttest(
    a, b, valid_a=None, valid_b=None, equal_var: bool = True
) -> tuple[float, float, int, int]:
    """Host side: two-sample t-test across seeds, as in the paper's tables.

    a: [S1], b: [S2] per-seed values; valid_a/valid_b: optional bool masks (e.g. `stabilised`).
    Seeds that are NaN or not valid are dropped before testing, and the counts that remain are
    returned so a table can say so. equal_var=True is Student's test (pooled variance),
    False is Welch's. Returns (t, p, n1, n2); t and p are NaN when either side has < 2 seeds.
    """
    xa, ka = _valid_values(a, valid_a)
    xb, kb = _valid_values(b, valid_b)
    xa, xb = xa[ka], xb[kb]
    if xa.size < 2 or xb.size < 2:
        return math.nan, math.nan, int(xa.size), int(xb.size)
    res = stats.ttest_ind(xa, xb, equal_var=equal_var)
    return float(res.statistic), float(res.pvalue), int(xa.size), int(xb.size)
