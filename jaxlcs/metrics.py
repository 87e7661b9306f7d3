"""Stability (SPEC 5.2) and the statistics of the paper's tables.

Trial layout (SPEC 1.1, 6.2): explore and exploit trials alternate, explore first, and every exploit
trial is followed by a probe trial from (0.25, 0.25). Counting explore + exploit trials from 0:

    trial:  0        1              2        3              4 ...
            explore  exploit+probe0 explore  exploit+probe1 explore ...

so probe k (0-based) follows exploit trial ``2k + 1`` (`probe_trial_index`). The time to stability
is the trial index that opens the first run of `window` consecutive optimal probes, i.e. the exploit
trial whose probe starts the streak. SPEC 5.2 ties this down: counting over explore + exploit trials
(the MLP's 11453.5 exceeds the 10,000 exploit trials) and timing the streak's start, not its end
(Q-learning's 82.6 is below the 100 trials that a 50-probe streak spans).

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


def probe_trial_index(k):
    """Trial index (explore + exploit, 0-based) of the exploit trial that probe `k` follows.

    Works elementwise on ints, numpy and jax arrays: ``2k + 1`` (module docstring).
    """
    return 2 * k + 1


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


def time_to_stability(optimal, window: int = STABILITY_WINDOW):
    """Time to stability per SPEC 5.2, counted over explore + exploit trials.

    optimal: [..., K] bool, probe k optimal (its moves equal n* from its jittered start).
    Returns ([...] int32 trial index opening the first `window`-probe streak, -1 where the run never
    stabilised; [...] bool stabilised). numpy in, numpy out; jax in, jax out.
    """
    start, found = first_streak(optimal, window)
    xp = jnp if isinstance(start, jax.Array) else np
    return xp.where(found, probe_trial_index(start), -1).astype(xp.int32), found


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
# The probe curves `optimal_probes` reads (checkpoints from before probe_goal lack one).
PROBE_CURVES = ("probe_steps", "probe_opt", "probe_goal", "probe_formations")


def probe_is_optimal(goal, steps, opt, formations, timeout: int | None, criterion="moves"):
    """Elementwise (scalars or numpy arrays): whether probes count as optimal, SPEC 5.2.

    timeout None (not TCS): reached the goal in exactly n* = `opt` moves. Under TCS, either
    reading of SPEC 5.2 [A]:

    - "moves": reached the goal in exactly n* moves and the fewest [M] formations,
      ceil(n* / timeout); the run's own `probe_optimal` curve (`runner.probe_optimal`);
    - "formations": reached the goal in the fewest [M] formations, however many moves. The paper
      calls a run stable after 50 probes with "an optimal steps-to-goal value", and under TCS its
      steps-to-goal counts [M] formations (SPEC 4.10)."""
    if criterion not in PROBE_CRITERIA:
        raise ValueError(f"criterion must be one of {PROBE_CRITERIA}, got {criterion!r}")
    opt = np.asarray(opt, int)
    optimal = np.asarray(goal, bool)
    if timeout is not None:
        optimal = optimal & (np.asarray(formations, int) == tcs.optimal_formations(opt, timeout))
    elif criterion != "moves":
        raise ValueError(f"criterion {criterion!r} needs a TCS timeout (formations)")
    if criterion == "moves":
        optimal = optimal & (np.asarray(steps, int) == opt)
    return optimal


def optimal_probes(curves: dict, timeout: int, criterion: str = "moves") -> np.ndarray:
    """[K] bool: which of a TCS seed's probes were optimal, from its probe curves (`probe_steps`,
    `probe_opt`, `probe_goal`, `probe_formations`), under either reading (`probe_is_optimal`)."""
    missing = [k for k in PROBE_CURVES if k not in curves]
    if missing:
        raise ValueError(f"the curves lack {missing} (a TCS run with probes records them)")
    return probe_is_optimal(
        curves["probe_goal"],
        curves["probe_steps"],
        curves["probe_opt"],
        curves["probe_formations"],
        timeout,
        criterion,
    )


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
