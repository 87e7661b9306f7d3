"""The loop every N-XCSF / TCS experiment script shares: run each configuration as one batched
`jaxlcs.runner.Run` over its seeds, checkpoint and resume, save curves and a summary, print a
table of ours beside the paper's with t-tests.

Layout of an experiment's results folder `<out>/` (what `jaxlcs.plots` and the notebooks read):
- `summary.json`: {"experiment", "profile", "machine", "configs": {name: entry}}, where an entry
  has the config, env, n_trials, wall time, seeds, counters and `metrics` (one
  `jaxlcs.metrics.summarise` dict per Table column);
- `<name>_curves.npz`: every per-trial curve as an [S, T] array (`Run.results()` curve names);
- `<name>.ckpt` while a configuration runs (resumed on restart), renamed `<name>.final.ckpt` when it
  finishes, so the notebooks can look inside the final population;
- with `--snapshot-every K`, `snapshots/<name>.trial<N>.ckpt`: the run's checkpoint at every K
  trials, to look inside or replay the population of that point.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import envs
from experiments.common import (
    format_table,
    machine_info,
    mean_std_text,
    read_json,
    require_at_least,
    write_json,
    write_npz,
)
from jaxlcs import metrics
from jaxlcs.config import XCSFConfig
from jaxlcs.results import Results
from jaxlcs.runner import Run

# Table column -> final population statistic of `Run.results()`.
METRIC_SOURCE = {
    "mutation": "mu",
    "neurons": "connected",
    "connectivity": "connectivity",
    "macroclassifiers": "macroclassifiers",
}
# Table column -> the curve whose last 10% of exploit trials it averages.
FINAL_CURVES = {
    "final_exploit_steps": "exploit_steps",
    "final_exploit_formations": "exploit_formations",
    "final_exploit_goal": "exploit_goal",
}
# stability: by the default probe rule (`metrics.DEFAULT_PROBE_RULE`: at the goal within n* of the
# unjittered probe start; under TCS also the fewest [M] formations); stability_exact: by the exact
# rule (exactly n* of the jittered start, the recorded `probe_optimal` curve); both from
# `Run.results()`. stability_formations: TCS runs only, time to stability counting a probe optimal
# when it takes the fewest [M] formations, however many moves (`metrics.optimal_probes`, SPEC 5.2
# [A]; the same under either rule).
COLUMNS = ("stability", "stability_exact", "stability_formations", *METRIC_SOURCE, *FINAL_CURVES)
STABILITY_COLUMNS = ("stability", "stability_exact", "stability_formations")
# Per-seed keys of `Run.results()` that are stability, not counters.
_STABILITY_KEYS = ("time_to_stability", "stabilised")


def shown_columns(probes: bool) -> tuple[str, ...]:
    """The `COLUMNS` a table shows: without probe starts (mountain car, Khepera) there is no time
    to stability, so its columns go rather than showing a row of unstable seeds."""
    return COLUMNS if probes else tuple(c for c in COLUMNS if c not in STABILITY_COLUMNS)


@dataclasses.dataclass(frozen=True)
class Spec:
    """One configuration of an experiment: a name (the summary key), an env and a config."""

    name: str
    env: str
    config: XCSFConfig
    env_params: object = None


def _results_dict(results) -> dict:
    """`Run.results()`'s dict as it is, or that of a `jaxlcs.Results` (`Results.to_dict`)."""
    return results.to_dict() if isinstance(results, Results) else results


def per_seed_metrics(results: dict | Results) -> dict[str, list]:
    """Table columns per seed from `Run.results()` or a `jaxlcs.Results` (seed records);
    stability (the default probe rule's) and stability_exact (results from before the rules
    lack it) are None for unstabilised seeds (and stability_formations, TCS runs with probes
    only, `formations_stability`).
    final_exploit_*: the mean over the last 10% of exploit trials (formations under TCS only; goal:
    the share of those trials that reached the goal rather than the trial cap)."""
    results = _results_dict(results)
    seeds = results["seeds"]
    out = {
        "stability": [
            s["time_to_stability"] if s["stabilised"] and results.get("probes", True) else None
            for s in seeds
        ],
        "stabilised": [s["stabilised"] for s in seeds],
    }
    if results.get("probes", True) and "stabilised_exact" in seeds[0]:
        out["stability_exact"] = [
            s["time_to_stability_exact"] if s["stabilised_exact"] else None for s in seeds
        ]
    if results.get("probes", True):
        by_formations = formations_stability(
            [s["curves"] for s in seeds], results["config"]["timeout"], results["config"].get("tcs")
        )
        if by_formations is not None:
            out["stability_formations"] = by_formations
    for col, stat in METRIC_SOURCE.items():
        out[col] = [s["final"][stat] for s in seeds]
    tail = max(1, results["n_trials"] // 20)  # the last 10% of exploit trials
    for col, curve in FINAL_CURVES.items():
        if curve in seeds[0]["curves"]:
            out[col] = [float(np.mean(s["curves"][curve][-tail:])) for s in seeds]
    return out


def formations_stability(
    curves: Sequence[dict], timeout: int, tcs: bool = True
) -> list[int | None] | None:
    """Per seed, the trial opening the first 50-probe streak of probes that take the fewest [M]
    formations (`metrics.optimal_probes(..., "formations")`); None where there is none. None
    instead of the list where the reading does not apply: a run without TCS, or curves from
    before `probe_goal` (checkpoints that lack one of `metrics.PROBE_CURVES`)."""
    if not tcs or not curves or not all(k in curves[0] for k in metrics.PROBE_CURVES):
        return None
    out = []
    for c in curves:
        t, found = metrics.time_to_stability(metrics.optimal_probes(c, timeout, "formations")[None])
        out.append(int(t[0]) if found[0] else None)
    return out


def save_curves(path: Path, results: dict) -> None:
    """Per-seed curves as [S, T] arrays (every seed runs the same number of each trial type)."""
    keys = results["seeds"][0]["curves"].keys()
    arrays = {k: np.stack([s["curves"][k] for s in results["seeds"]]) for k in keys}
    arrays["seeds"] = np.array([s["seed"] for s in results["seeds"]])
    write_npz(path, arrays)


def summarise_config(results: dict | Results) -> dict:
    """The summary.json entry of one configuration, from `Run.results()` or a `jaxlcs.Results`:
    its settings, seeds, counters and each Table column's `metrics.summarise` dict."""
    results = _results_dict(results)
    m = per_seed_metrics(results)
    counters = [k for k in results["seeds"][0] if k not in ("seed", "curves", "final")]
    counters = [k for k in counters if not k.startswith(_STABILITY_KEYS)]
    entry = {
        "env": results["env"],
        "env_params": results["env_params"],
        "config": results["config"],
        "n_trials": results["n_trials"],
        "probes": results.get("probes", True),
        "wall_time_s": results["wall_time"],
        "env_steps": results["steps_taken"],
        "seeds": [s["seed"] for s in results["seeds"]],
        "counters": {k: [s[k] for s in results["seeds"]] for k in counters},
        "stabilised": m["stabilised"],
        "metrics": {},
    }
    for col in COLUMNS:
        if col in m:
            vals = [np.nan if v is None else v for v in m[col]]
            entry["metrics"][col] = metrics.summarise(vals)
    return entry


def column_values(entry: dict, col: str) -> list[float] | None:
    if col not in entry["metrics"]:
        return None
    return [np.nan if v is None else v for v in entry["metrics"][col]["values"]]


def table(summary: dict, names: Sequence[str], paper: dict) -> str:
    """Ours (mean ± std over seeds) beside the paper's, with the two-sample t-test p-value of the
    first two configurations (unstabilised seeds dropped, as `metrics.ttest`)."""
    names = [n for n in names if n in summary.get("configs", {})]
    header = ["metric", *[f"{n} (ours)" for n in names], *[f"{n} (paper)" for n in names]]
    header += ["p (ours)", "p (paper)"]
    rows = []
    probes = any(summary["configs"][n].get("probes", True) for n in names)
    for col in shown_columns(probes):
        vals = [column_values(summary["configs"][n], col) for n in names]
        if all(v is None for v in vals):
            continue
        ours = []
        for n, v in zip(names, vals, strict=True):
            text = "n/a" if v is None else mean_std_text(v)
            if col in STABILITY_COLUMNS and v is not None:
                text += f" ({summary['configs'][n]['metrics'][col]['n']}/{len(v)} stable)"
            ours.append(text)
        paper_vals = [str(paper.get(col, {}).get(n, "")) for n in names]
        p_ours = ""
        if len(names) == 2 and all(v is not None for v in vals):
            _, p, _, _ = metrics.ttest(*vals)
            p_ours = "n/a" if not np.isfinite(p) else f"{p:.3g}"
        rows.append([col, *ours, *paper_vals, p_ours, str(paper.get(col, {}).get("p", ""))])
    return format_table(header, rows)


def run_specs(
    experiment: str,
    profile: str,
    specs: Sequence[Spec],
    out: Path,
    n_seeds: int,
    n_trials: int,
    force: bool = False,
    progress: bool = True,
    probes: bool = True,
    first_seed: int = 0,
    snapshot_every: int | None = None,
) -> dict:
    """Run every spec not finished earlier (resuming from its checkpoint), saving as it goes.

    A finished configuration is in `summary.json` and is skipped unless `force`; one finished with
    other settings (config, env and its params, trials, seeds) is rerun. A checkpoint for other
    settings is set aside and the configuration starts afresh. The seeds are
    `first_seed .. first_seed + n_seeds - 1`. With `snapshot_every` K, each configuration also
    keeps its checkpoint at every K trials in `<out>/snapshots/<name>.trial<N>.ckpt` (`Run.run`).
    """
    if n_seeds < 1:
        raise ValueError(f"n_seeds must be at least 1, got {n_seeds}")
    if first_seed < 0:
        raise ValueError(f"first_seed must be 0 or more, got {first_seed}")
    seeds = list(range(first_seed, first_seed + n_seeds))
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "summary.json"
    summary = read_json(summary_path)
    summary.setdefault("configs", {})
    summary.update(experiment=experiment, profile=profile, machine=machine_info())
    for spec in specs:
        params = spec.env_params if spec.env_params is not None else envs.make(spec.env)[1]
        want = _settings(spec.config, spec.env, params, n_trials, seeds)
        entry = summary["configs"].get(spec.name)
        if entry is not None and not force:
            # A result from before env params were recorded ran on the env's defaults: it is
            # reused only for a spec that asks for the defaults.
            legacy = params if spec.env_params is None else None
            if entry_settings(entry, legacy) == want:
                print(f"{spec.name}: finished earlier, skipping (use --force to rerun)")
                continue
            print(f"{spec.name}: the result in {summary_path} is for other settings; rerunning")
        ckpt = out / f"{spec.name}.ckpt"
        run = None
        if ckpt.exists() and not force:
            run = Run.load(ckpt)
            have = _settings(run.config, run.env_name, run.env_params, run.n_trials, run.seeds)
            if have != want:
                print(f"{spec.name}: checkpoint {ckpt} is for other settings; starting afresh")
                run = None
            else:
                done = int(run.trials_done.sum())
                print(f"{spec.name}: resuming from {ckpt} ({done} trials done)")
        if run is None:
            run = Run(
                spec.env,
                spec.config,
                seeds=seeds,
                n_trials=n_trials,
                probes=probes,
                env_params=spec.env_params,
            )
        results = run.run(
            progress=progress,
            checkpoint=ckpt,
            desc=f"{spec.name} {spec.env}",
            snapshot_every=snapshot_every,
            snapshot_dir=out / "snapshots" if snapshot_every is not None else None,
            snapshot_name=spec.name,
        )
        save_curves(out / f"{spec.name}_curves.npz", results)
        summary["configs"][spec.name] = summarise_config(results)
        write_json(summary_path, summary)
        os.replace(ckpt, out / f"{spec.name}.final.ckpt")
    return summary


def as_json(obj) -> dict:
    """A config or env params dataclass as summary.json stores it (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(obj)))


# Config fields that choose how a run computes, not what: the results are equal bit for bit
# (tests/jaxlcs/test_native.py), so a result or checkpoint is reused across them.
EXECUTION_FIELDS = ("snn_kernel", "snn_kernel_threads")


def _config_settings(config: dict) -> dict:
    return {k: v for k, v in config.items() if k not in EXECUTION_FIELDS}


def _settings(config: XCSFConfig, env: str, env_params, n_trials: int, seeds) -> tuple:
    """What a finished result or a checkpoint must share with a spec to be reused."""
    seeds = [int(s) for s in seeds]
    return _config_settings(as_json(config)), env, as_json(env_params), n_trials, seeds


@functools.cache
def _default_params(env: str) -> dict:
    """A registered env's default params as summary.json stores them, built once per process
    (Khepera's load the MJX model). Callers copy it, never change it."""
    return as_json(envs.make(env)[1])


def entry_settings(entry: dict, legacy_params=None) -> tuple:
    """`_settings` of a finished summary entry. A config or env-param field the entry predates
    counts as its default; an entry without env params counts as run with `legacy_params` (None:
    unknown, which matches nothing)."""
    config = _config_settings({**as_json(XCSFConfig()), **entry.get("config", {})})
    if "env_params" in entry:
        params = entry["env_params"]
        if entry.get("env") in envs.REGISTRY:  # a param field the entry predates: its default
            params = {**_default_params(entry["env"]), **params}
    else:
        params = None if legacy_params is None else as_json(legacy_params)
    seeds = [int(s) for s in entry.get("seeds", ())]
    return config, entry.get("env"), params, entry.get("n_trials"), seeds


def profile_of(args, profiles: dict) -> tuple[str, dict]:
    """The profile an `experiment_parser` command line asked for (--quick is the default)."""
    name = "paper" if args.paper else "quick"
    return name, profiles[name]


def results_folder(experiment: str, args, profile_name: str) -> Path:
    """--out, else results/<experiment>-<profile>."""
    return args.out or Path("results") / f"{experiment}-{profile_name}"


def run_profile(
    experiment: str, args, profiles: dict, specs: Sequence[Spec], names: Sequence[str], paper: dict
) -> dict:
    """`run_specs` with the seeds, trials and folder of the command line's profile, then the
    table. Profiles map "quick"/"paper" to at least {"seeds", "trials"}."""
    name, profile = profile_of(args, profiles)
    if args.snapshot_every is not None:
        require_at_least("--snapshot-every", args.snapshot_every, 1)
    specs = with_mu_max(with_phi(with_eps0_abs(specs, args), args), args)
    out = results_folder(experiment, args, name)
    summary = run_specs(
        experiment,
        name,
        specs,
        out,
        args.seeds or profile["seeds"],
        args.trials or profile["trials"],
        args.force,
        not args.no_progress,
        probes=profile.get("probes", True),
        first_seed=args.first_seed,
        snapshot_every=args.snapshot_every,
    )
    return finish(summary, names, paper, out)


def with_eps0_abs(specs: Sequence[Spec], args) -> list[Spec]:
    """The specs with `--eps0-abs X` applied (eps0 = X in payoff units, an ablation of SPEC 8.1),
    or unchanged without it. The threshold is part of the settings, so a result for another one is
    rerun, not reused."""
    value = getattr(args, "eps0_abs", None)
    if value is None:
        return list(specs)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"--eps0-abs must be a finite number > 0, got {value}")
    if getattr(args, "eps0", "relative") != "relative":
        raise ValueError("--eps0-abs sets eps0 itself; leave --eps0 at its default, relative")
    return _with_fields(specs, eps0=value, eps0_relative=False)


def with_phi(specs: Sequence[Spec], args) -> list[Spec]:
    """The specs with `--phi X` (`common.add_phi_option`) applied to every TCS configuration, or
    unchanged without it; non-TCS baselines have no eq. 7 and keep theirs. phi is part of the
    settings, so a result for another one is rerun, not reused; the config refuses a negative
    value with a `ValueError` naming phi."""
    value = getattr(args, "phi", None)
    if value is None:
        return list(specs)
    return _with_fields(specs, tcs_only=True, phi=value)


def with_mu_max(specs: Sequence[Spec], args) -> list[Spec]:
    """The specs with `--mu-max X` (an ablation: mu's ceiling, `XCSFConfig.mu_max`) applied to
    every configuration, or unchanged without it. The ceiling is part of the settings, so a result
    for another one is rerun, not reused; the config refuses a value outside [rate_min, 1] with a
    `ValueError` naming mu_max."""
    value = getattr(args, "mu_max", None)
    if value is None:
        return list(specs)
    return _with_fields(specs, mu_max=value)


def _with_fields(specs: Sequence[Spec], tcs_only: bool = False, **fields) -> list[Spec]:
    """The specs with config `fields` replaced (only in TCS configurations if `tcs_only`)."""
    return [
        dataclasses.replace(s, config=s.config.replace(**fields))
        if s.config.tcs or not tcs_only
        else s
        for s in specs
    ]


def finish(summary: dict, names: Sequence[str], paper: dict, out: Path) -> dict:
    print(table(summary, names, paper))
    print(f"results in {out}")
    sys.stdout.flush()
    return summary
