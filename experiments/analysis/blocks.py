"""A run's learning curve as a table: per block of K exploit trials (and K probes), seed by seed,
from its saved curves or from the checkpoint of a run that is still going or was stopped.

    python -m experiments.analysis.blocks results/khepera-n3000-mlp --every 25
    python -m experiments.analysis.blocks results/grid_tcs-paper-seed0:snn --every 250
    python -m experiments.analysis.blocks results/khepera-n3000-mlp/mlp.ckpt --every 25 --within 11

Each argument is a results folder (`experiments.driver`'s layout), `FOLDER:NAME` for one of its
configurations, or a `<name>.ckpt` / `<name>.final.ckpt` file. A folder's configuration is read
from `<name>_curves.npz` when it finished, else from its `<name>.ckpt`. Per block, per seed:

- exploit trials: mean and median steps (moves on the grid, control periods on Khepera), the mean
  [M] formations under TCS and, in runs that record them, the mean drops of the set in control
  per reason (the table shows the forced ones, a Khepera bump, and the timeouts; the JSON all
  four, `drop_*_mean`), and the share that reached the goal; with `--within F`, also how many
  reached the goal within F formations (eq. 7 pays the goal's set more than ε0 = 5 only up to
  about 11 formations at φ = 0.45);
- probes, where the run has them: the share optimal (`jaxlcs.runner.probe_optimal`), the share
  that reached the goal, under TCS the share that took the fewest [M] formations however many
  moves (SPEC 5.2's other reading, `jaxlcs.metrics.probe_is_optimal`), and the longest streak of
  optimal probes inside the block;
- the population at the block's end (the last record at or before it; explore and exploit
  trials alternate, SPEC 1.1, so exploit trial j ends at explore + exploit trial 2j + 2): μ,
  connected hidden neurons and macroclassifiers.

The last block holds what is left when the trials done are not a multiple of K. `--json PATH` also
writes the rows to a file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from experiments.common import (
    checkpoint_name,
    config_name,
    format_table,
    read_checkpoint,
    read_json,
    require_at_least,
    write_json,
)
from jaxlcs import metrics, tcs

STATE_COLUMNS = ("mu", "connected", "macroclassifiers")


def _tcs_timeout(config) -> int | None:
    """The TCS timeout of a config (a dataclass or its JSON dict), None without TCS."""
    get = config.get if isinstance(config, dict) else lambda k: getattr(config, k, None)
    return int(get("timeout")) if get("tcs") else None


def _checkpoint(path: Path) -> tuple[list[dict], list[int], int | None]:
    blob = read_checkpoint(path)
    curves = [{k: np.asarray(v) for k, v in c.items()} for c in blob["curves"]]
    return curves, [int(s) for s in blob["seeds"]], _tcs_timeout(blob["config"])


def _names(folder: Path) -> list[str]:
    names = {p.name.removesuffix("_curves.npz") for p in folder.glob("*_curves.npz")}
    names |= {checkpoint_name(p) for p in folder.glob("*.ckpt")}
    return sorted(names)


def load(arg: str) -> dict:
    """{"label", "name", "seeds", "curves": one dict of numpy curves per seed, "source",
    "timeout": the TCS timeout or None} for one argument; a `ValueError` says what is missing."""
    if arg.endswith(".ckpt"):
        path = Path(arg)
        name = checkpoint_name(path)
    else:
        folder, _, name = arg.partition(":")
        name, path = _folder_source(Path(folder), name)
    if path.name.endswith("_curves.npz"):
        with np.load(path) as f:
            arrays = dict(f)
        n_seeds = len(next(iter(arrays.values())))
        curves = [{k: v[i] for k, v in arrays.items()} for i in range(n_seeds)]
        entry = read_json(path.parent / "summary.json").get("configs", {}).get(name, {})
        seeds = [int(s) for s in entry.get("seeds", range(n_seeds))]
        timeout = _tcs_timeout(entry["config"]) if "config" in entry else None
    else:
        curves, seeds, timeout = _checkpoint(path)
    return {"label": arg, "name": name, "seeds": seeds, "curves": curves, "source": str(path),
            "timeout": timeout}  # fmt: skip


def _folder_source(folder: Path, name: str) -> tuple[str, Path]:
    """The configuration a `FOLDER[:NAME]` argument names, and what it reads: the configuration's
    curves when it finished, else its running (or final) checkpoint."""
    if not folder.is_dir():
        raise ValueError(f"results folder {folder} does not exist")
    names = _names(folder)
    if not names:
        raise ValueError(f"{folder} holds no curves (*_curves.npz) and no checkpoint (*.ckpt)")
    name = config_name(folder, name, names)
    for path in (folder / f"{name}_curves.npz", folder / f"{name}.ckpt"):
        if path.is_file():
            return name, path
    return name, folder / f"{name}.final.ckpt"  # `_names` found one of the three


def _spans(n: int, every: int) -> list[tuple[int, int]]:
    return [(lo, min(lo + every, n)) for lo in range(0, n, every)]


def state_at(curves: dict, ee_trial: int) -> dict:
    """The recorded population statistics at the last record at or before `ee_trial` explore +
    exploit trials (NaN before the first)."""
    at = np.asarray(curves.get("stats_trial", ()), int)
    i = int(np.searchsorted(at, ee_trial, side="right")) - 1
    return {k: float(curves[k][i]) if i >= 0 and k in curves else np.nan for k in STATE_COLUMNS}


def seed_blocks(
    curves: dict, every: int, within: int | None = None, timeout: int | None = None
) -> list[dict]:
    """One row per block of `every` exploit trials of one seed's curves (module docstring);
    `timeout`, a TCS run's, adds the share of probes that took the fewest [M] formations."""
    require_at_least("every", every, 1)
    if within is not None:
        require_at_least("within", within, 1)
    steps = np.asarray(curves.get("exploit_steps", ()), float)
    forms = curves.get("exploit_formations")
    goal = curves.get("exploit_goal")
    probe_opt = curves.get("probe_optimal")
    probe_goal = curves.get("probe_goal")
    rows = []
    for lo, hi in _spans(steps.size, every):
        row = {
            "exploit_trials": [lo, hi],
            "steps_mean": float(steps[lo:hi].mean()),
            "steps_median": float(np.median(steps[lo:hi])),
        }
        if forms is not None and len(forms) >= hi:
            f = np.asarray(forms[lo:hi], float)
            row["formations_mean"] = float(f.mean())
        for r in tcs.DROPS:  # curves since the per-trial drops were recorded
            d = curves.get(f"exploit_{r}")
            if d is not None and len(d) >= hi:
                row[f"{r}_mean"] = float(np.asarray(d[lo:hi], float).mean())
        if goal is not None and len(goal) >= hi:
            g = np.asarray(goal[lo:hi], bool)
            row["goal_share"] = float(g.mean())
            if within is not None and "formations_mean" in row:
                row["goal_within"] = int((g & (f <= within)).sum())
        if probe_opt is not None and len(probe_opt) > lo:
            # Probes follow exploit trials one for one (SPEC 1.1): the block's probes.
            o = np.asarray(probe_opt[lo:hi], bool)
            row["probes"] = [lo, lo + o.size]
            row["probe_optimal"] = float(o.mean())
            row["probe_streak"] = int(metrics.longest_streak(o[None])[0])
            if probe_goal is not None and len(probe_goal) > lo:
                row["probe_goal"] = float(np.asarray(probe_goal[lo:hi], bool).mean())
            if timeout is not None and all(k in curves for k in metrics.PROBE_CURVES):
                block = {k: np.asarray(curves[k][lo:hi]) for k in metrics.PROBE_CURVES}
                fewest = metrics.optimal_probes(block, timeout, "formations")
                row["probe_fewest"] = float(fewest.mean())
        row.update(state_at(curves, 2 * hi))
        rows.append(row)
    return rows


def _fmt(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, float) and value.is_integer():
        return str(int(value))  # counts (macroclassifiers) in full, not as 1.305e+04
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


TEXT_COLUMNS = (
    ("exploit", lambda r: f"{r['exploit_trials'][0]}-{r['exploit_trials'][1] - 1}"),
    ("steps", lambda r: _fmt(r["steps_mean"])),
    ("median", lambda r: _fmt(r["steps_median"])),
    ("[M]", lambda r: _fmt(r.get("formations_mean"))),
    ("forced", lambda r: _fmt(r.get("drop_forced_mean"), 3)),
    ("timeout", lambda r: _fmt(r.get("drop_timeout_mean"), 3)),
    ("goal", lambda r: _fmt(r.get("goal_share"), 2)),
    ("goal within F", lambda r: _fmt(r.get("goal_within"))),
    ("probe optimal", lambda r: _fmt(r.get("probe_optimal"), 2)),
    ("probe goal", lambda r: _fmt(r.get("probe_goal"), 2)),
    ("probe fewest [M]", lambda r: _fmt(r.get("probe_fewest"), 2)),
    ("probe streak", lambda r: _fmt(r.get("probe_streak"))),
    ("μ", lambda r: _fmt(r["mu"], 3)),
    ("neurons", lambda r: _fmt(r["connected"], 3)),
    ("macro", lambda r: _fmt(r["macroclassifiers"])),
)


def report(run: dict, per_seed: list[list[dict]], within: int | None) -> str:
    """The printed tables, one per seed, without the columns no row has."""
    lines = [f"{run['label']} ({run['name']}, from {run['source']})"]
    for seed, rows in zip(run["seeds"], per_seed, strict=True):
        cols = [
            (h, f)
            for h, f in TEXT_COLUMNS
            if any(f(r) != "-" for r in rows) or h in ("exploit", "steps")
        ]
        header = [h if h != "goal within F" else f"goal within {within} [M]" for h, _ in cols]
        lines.append(f"seed {seed}: {len(rows)} blocks")
        lines.append(format_table(header, [[f(r) for _, f in cols] for r in rows]))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("run", help="FOLDER, FOLDER:NAME or a .ckpt file")
    ap.add_argument("--every", type=int, default=25, help="exploit trials per block (default 25)")
    ap.add_argument(
        "--within",
        type=int,
        help="also count the exploit trials per block that reached the goal within this many [M]",
    )
    ap.add_argument("--json", type=Path, help="also write the rows to this file")
    args = ap.parse_args(argv)
    require_at_least("--every", args.every, 1)
    if args.within is not None:
        require_at_least("--within", args.within, 1)
    run = load(args.run)
    per_seed = [seed_blocks(c, args.every, args.within, run["timeout"]) for c in run["curves"]]
    print(report(run, per_seed, args.within))
    out = {
        "label": run["label"],
        "name": run["name"],
        "source": run["source"],
        "every": args.every,
        "within": args.within,
        "seeds": {str(s): rows for s, rows in zip(run["seeds"], per_seed, strict=True)},
    }
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
