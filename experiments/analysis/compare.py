"""Two finished configurations side by side, seed by seed, with t-tests: an ablation against its
baseline, one seed range against another, or one experiment's configuration against another's.

    python -m experiments.grid_tcs --quick --net snn --out results/tcs-phi045
    python -m experiments.grid_tcs --quick --net snn --phi 0 --out results/tcs-phi0
    python -m experiments.analysis.compare results/tcs-phi045 results/tcs-phi0
    python -m experiments.analysis.compare results/grid_tcs-quick:snn results/grid_tcs-quick:mlp

Each argument is a results folder (`experiments.driver`'s layout) or `FOLDER:NAME` for one of its
configurations; a folder that holds one configuration needs no name. A run that is still going or
was stopped compares on what its checkpoint holds so far: name the `<name>.ckpt` file itself
(`python -m experiments.analysis.compare results/a/snn.ckpt results/b/snn.ckpt`); its seeds may
have done different numbers of trials, its "final" figures are the last recorded, and its final
exploit columns the mean over the last 10% of the exploit trials done. What is compared, per seed:
- the experiment tables' columns from `summary.json` (stability over the stabilised seeds only, as
  in the tables; under TCS also stability_formations, counting a probe optimal when it takes the
  fewest [M] formations however many moves, from the curves where an older summary lacks it; μ,
  neurons, connectivity, macroclassifiers, the final exploit steps, [M] formations under TCS,
  and goal share);
- from the probe curves (`<name>_curves.npz`), where both have probes: the share of optimal
  probes over the whole run and over its last 10%, the share that reached the goal, and the
  longest streak of optimal probes (50 make a run stable, SPEC 5.2).

The table gives mean ± std over seeds and Student's two-sample p (`jaxlcs.metrics.ttest`); above it
are the settings that differ between the two (config fields, env, env params, trials), so the
table says what the comparison is of. `--json PATH` also writes it all to a file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from experiments import driver
from experiments.common import (
    checkpoint_name,
    config_name,
    format_table,
    mean_std_text,
    read_checkpoint,
    read_json,
    write_json,
)
from jaxlcs import metrics

PROBE_COLUMNS = (
    "optimal_probes",
    "optimal_probes_last10",
    "probe_goal",
    "longest_optimal_streak",
)


def probe_columns(optimal: list, goal: list | None) -> dict[str, np.ndarray]:
    """Per-seed probe statistics from each seed's probe curves (they may differ in length, as a
    checkpoint's seeds do); empty without probes."""
    opt = [np.asarray(o, bool) for o in optimal]
    if not opt or min(o.size for o in opt) == 0:
        return {}
    out = {
        "optimal_probes": np.array([o.mean() for o in opt]),
        "optimal_probes_last10": np.array([o[-max(1, o.size // 10) :].mean() for o in opt]),
        "longest_optimal_streak": np.array(
            [metrics.longest_streak(o[None])[0] for o in opt], float
        ),
    }
    if goal is not None:
        out["probe_goal"] = np.array([np.asarray(g, bool).mean() for g in goal])
    return out


def formations_column(curves: list[dict], timeout: int, tcs: bool) -> np.ndarray | None:
    """[S] `driver.formations_stability` of each seed's probe curves, NaN where it never
    stabilised (the other columns' convention); None where the reading does not apply."""
    by_formations = driver.formations_stability(curves, timeout, tcs)
    if by_formations is None:
        return None
    return np.array([np.nan if t is None else float(t) for t in by_formations])


def checkpoint_entry(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A summary-like entry and the per-seed columns of a run's checkpoint, so far."""
    blob = read_checkpoint(path)
    curves = blob["curves"]
    entry = {
        "env": blob["env"],
        "env_params": driver.as_json(blob["env_params"]),
        "config": driver.as_json(blob["config"]),
        "n_trials": blob["n_trials"],
        "probes": blob["probes"],
        "seeds": [int(s) for s in blob["seeds"]],
        "ee_done": [int(t) for t in blob["ee_done"]],
    }
    columns = {}
    if blob["probes"]:
        stability = []
        for c in curves:
            t, found = metrics.time_to_stability(np.asarray(c["probe_optimal"], bool)[None])
            stability.append(float(t[0]) if found[0] else np.nan)
        columns["stability"] = np.array(stability)
        by_formations = formations_column(curves, blob["config"].timeout, blob["config"].tcs)
        if by_formations is not None:
            columns["stability_formations"] = by_formations
    for col, stat in driver.METRIC_SOURCE.items():
        columns[col] = np.array([c[stat][-1] if len(c[stat]) else np.nan for c in curves], float)
    for col, curve in driver.FINAL_CURVES.items():
        if all(len(c.get(curve, ())) for c in curves):
            tails = [np.asarray(c[curve], float) for c in curves]
            columns[col] = np.array([t[-max(1, t.size // 10) :].mean() for t in tails])
    if blob["probes"]:
        goal = [c["probe_goal"] for c in curves] if "probe_goal" in curves[0] else None
        columns.update(probe_columns([c["probe_optimal"] for c in curves], goal))
    return entry, columns


def load(arg: str) -> dict:
    """{"label", "folder", "name", "entry", "columns": {column: [S] per-seed values}} for one
    `FOLDER[:NAME]` argument; a `ValueError` says what is missing."""
    if arg.endswith(".ckpt"):
        path = Path(arg)
        entry, columns = checkpoint_entry(path)
        name = checkpoint_name(path)
        return {"label": arg, "folder": str(path.parent), "name": name, "entry": entry,
                "columns": columns}  # fmt: skip
    folder, _, name = arg.partition(":")
    folder = Path(folder)
    summary = read_json(folder / "summary.json")
    configs = summary.get("configs", {})
    if not configs:
        raise ValueError(
            f"{folder} holds no finished configuration (no summary.json with configs): finish "
            "or resume its run first"
        )
    name = config_name(folder, name, configs)
    entry = configs[name]
    columns = {}
    for col in driver.shown_columns(entry.get("probes", True)):
        values = driver.column_values(entry, col)
        if values is not None:
            columns[col] = np.asarray(values, float)
    curves_path = folder / f"{name}_curves.npz"
    if entry.get("probes", True) and curves_path.exists():
        with np.load(curves_path) as curves:
            if "probe_optimal" in curves:
                goal = list(curves["probe_goal"]) if "probe_goal" in curves else None
                columns.update(probe_columns(list(curves["probe_optimal"]), goal))
            if "stability_formations" not in columns and "probe_opt" in curves:
                # A summary from before the column: the curves give it.
                keys = [k for k in metrics.PROBE_CURVES if k in curves]
                seeds = range(len(curves["probe_opt"]))
                per_seed = [{k: curves[k][i] for k in keys} for i in seeds]
                cfg = entry["config"]
                by_formations = formations_column(per_seed, cfg["timeout"], cfg.get("tcs"))
                if by_formations is not None:
                    columns["stability_formations"] = by_formations
    return {"label": arg, "folder": str(folder), "name": name, "entry": entry, "columns": columns}


def differing_settings(a: dict, b: dict) -> list[tuple[str, object, object]]:
    """(setting, a's value, b's value) for every setting the two entries do not share: config
    fields (the LIF kernel choice and other execution fields excluded, as `experiments.driver`
    does), env, env params, trials, probes."""
    ca, ea, pa, na, _ = driver.entry_settings(a["entry"])
    cb, eb, pb, nb, _ = driver.entry_settings(b["entry"])
    out = [(k, ca.get(k), cb.get(k)) for k in sorted(set(ca) | set(cb)) if ca.get(k) != cb.get(k)]
    for key, va, vb in (("env", ea, eb), ("env_params", pa, pb), ("n_trials", na, nb)):
        if va != vb:
            out.append((key, va, vb))
    probes = a["entry"].get("probes", True), b["entry"].get("probes", True)
    if probes[0] != probes[1]:
        out.append(("probes", *probes))
    return out


def compare(a: dict, b: dict) -> dict:
    """Per column: both sides' per-seed values, mean ± std, and the t-test (stability over the
    stabilised seeds only, as the tables)."""
    rows = {}
    for col in (*driver.COLUMNS, *PROBE_COLUMNS):
        if col not in a["columns"] or col not in b["columns"]:
            continue
        va, vb = a["columns"][col], b["columns"][col]
        t, p, n1, n2 = metrics.ttest(va, vb)
        rows[col] = {
            "a": metrics.summarise(va),
            "b": metrics.summarise(vb),
            "t": None if not np.isfinite(t) else t,
            "p": None if not np.isfinite(p) else p,
            "n": [n1, n2],
        }
    return rows


def _text(col: str, values: np.ndarray) -> str:
    text = mean_std_text(values)
    if col in driver.STABILITY_COLUMNS:
        text += f" ({int(np.isfinite(values).sum())}/{values.size} stable)"
    return text


def _side(key: str, side: dict) -> str:
    entry = side["entry"]
    text = f"{key}: {side['label']} ({side['name']}, seeds {entry.get('seeds')}"
    if "ee_done" in entry:
        done, n = entry["ee_done"], entry["n_trials"]
        text += f", a checkpoint at {done} of {n} explore + exploit trials"
    return text + ")"


def report(a: dict, b: dict, diff: list, rows: dict) -> str:
    """The printed comparison of `differing_settings(a, b)` and `compare(a, b)`."""
    lines = [_side("A", a), _side("B", b)]
    if diff:
        lines.append("settings that differ (A | B):")
        lines += [f"  {k}: {va} | {vb}" for k, va, vb in diff]
    else:
        lines.append("same settings (only the seeds may differ)")
    table = []
    for col, r in rows.items():
        p = "n/a" if r["p"] is None else f"{r['p']:.3g}"
        table.append([col, _text(col, a["columns"][col]), _text(col, b["columns"][col]), p])
    lines.append(format_table(["metric", "A", "B", "p"], table))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("a", help="FOLDER or FOLDER:NAME (the baseline)")
    ap.add_argument("b", help="FOLDER or FOLDER:NAME (compared with A)")
    ap.add_argument("--json", type=Path, help="also write the comparison to this file")
    args = ap.parse_args(argv)
    a, b = load(args.a), load(args.b)
    diff, rows = differing_settings(a, b), compare(a, b)
    print(report(a, b, diff, rows))
    out = {
        "a": {k: a[k] for k in ("label", "folder", "name")} | {"seeds": a["entry"].get("seeds")},
        "b": {k: b[k] for k in ("label", "folder", "name")} | {"seeds": b["entry"].get("seeds")},
        "differing_settings": [list(d) for d in diff],
        "metrics": rows,
    }
    if args.json:
        write_json(args.json, out)
    sys.stdout.flush()
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
