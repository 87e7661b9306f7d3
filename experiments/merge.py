"""Join the results folders of one experiment run on separate seeds into one folder and table.

    python -m experiments.khepera --paper --seeds 1 --first-seed 0 --out results/khepera-s0
    python -m experiments.khepera --paper --seeds 1 --first-seed 1 --out results/khepera-s1
    python -m experiments.merge --out results/khepera-paper results/khepera-s0 results/khepera-s1

A paper profile can take days on one machine; `--first-seed` runs some of its seeds on each
machine (or session), and this script puts them back together. For the paper's tables
`experiments.campaign` does this without the merging: one record per seed under
`results/paper/`, resumed seed by seed, and `--ray` to spread the seeds (docs/results.md);
this script stays for the scripts' own results folders (ablations, other settings).

Every configuration a folder holds must have been run with the same settings in every folder
that holds it (config, env and its params, trials, probes; the LIF kernel choice does not
count, as in `experiments.driver`), and no seed may appear twice: otherwise a `ValueError`
names the folder and what differs.

What `<out>/` gets:
- `summary.json` as `experiments.driver` writes it, over all the seeds: per-seed lists (seeds,
  counters, stabilised, Khepera's switches, mountain car's policy reports, ...) are joined in order
  of the first seed of each folder, every Table column is summarised again over the joined seeds,
  `wall_time_s` and `env_steps` are the folders' sums, and `parts` lists each folder with its
  seeds, wall time and machine;
- `<name>_curves.npz`: each curve joined along the seed axis.

The final checkpoints stay in their folders (`parts` says where); the table printed is the
experiment's own, with the t-tests over the joined seeds.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from experiments import driver
from experiments.common import read_json, write_json, write_npz
from jaxlcs import metrics

# Entry fields summed over the folders.
SUMMED = ("wall_time_s", "env_steps")
# Experiments whose results folders `experiments.driver` writes (grid_qlearning has its own).
EXPERIMENTS = ("grid_nxcsf", "grid_tcs", "grid_tcs_small_step", "mountain_car", "khepera")


def _load(folder: Path) -> dict:
    path = folder / "summary.json"
    if not path.exists():
        raise ValueError(f"{folder}: no summary.json (is it a finished results folder?)")
    summary = read_json(path)
    if summary.get("experiment") not in EXPERIMENTS:
        raise ValueError(
            f"{folder}: experiment {summary.get('experiment')!r} cannot be merged; "
            f"allowed: {', '.join(EXPERIMENTS)}"
        )
    return summary


def _settings(entry: dict) -> dict:
    """What every folder's entry must share: `driver.entry_settings` less the seeds (a config
    field an entry predates counts as its default), and whether it ran probes."""
    config, env, env_params, n_trials, _ = driver.entry_settings(entry)
    settings = {"config": config, "env": env, "env_params": env_params, "n_trials": n_trials}
    return {**settings, "probes": entry.get("probes", True)}


def _per_seed(value, n: int) -> bool:
    return isinstance(value, list) and len(value) == n


def merge_entries(name: str, parts: Sequence[tuple[Path, dict, dict]]) -> dict:
    """One configuration's summary entries (folder, entry, machine), in seed order, as one."""
    (first_folder, first, _), *rest = parts
    want = _settings(first)
    for folder, entry, _ in rest:
        have = _settings(entry)
        for key in want:
            if have[key] != want[key]:
                diff = key
                if key == "config":
                    fields = sorted(set(want[key]) | set(have[key]))
                    diff = ", ".join(
                        f"config.{f}" for f in fields if want[key].get(f) != have[key].get(f)
                    )
                raise ValueError(
                    f"{name}: {folder} was run with other settings than {first_folder} ({diff})"
                )
    seen: dict[int, Path] = {}
    for folder, entry, _ in parts:
        for s in entry["seeds"]:
            if s in seen:
                raise ValueError(f"{name}: seed {s} is in both {seen[s]} and {folder}")
            seen[s] = folder

    merged = {k: first.get(k) for k in ("env", "env_params", "config", "n_trials", "probes")}
    for key in SUMMED:
        merged[key] = sum(entry.get(key, 0) for _, entry, _ in parts)
    merged["parts"] = [
        {"folder": str(f), "seeds": e["seeds"], "wall_time_s": e.get("wall_time_s"), "machine": m}
        for f, e, m in parts
    ]
    done = {"metrics", *merged}
    entries = [entry for _, entry, _ in parts]
    sizes = [len(entry["seeds"]) for entry in entries]
    for key in first:
        if key in done:
            continue
        values = [entry.get(key) for entry in entries]
        if all(_per_seed(v, n) for v, n in zip(values, sizes, strict=True)):
            merged[key] = [x for v in values for x in v]
        elif all(isinstance(v, dict) for v in values) and all(
            set(v) == set(values[0]) and all(_per_seed(x, n) for x in v.values())
            for v, n in zip(values, sizes, strict=True)
        ):
            merged[key] = {k: [x for v in values for x in v[k]] for k in values[0]}
        elif all(v == values[0] for v in values):
            merged[key] = values[0]
        else:
            print(f"{name}: {key!r} differs between the folders and is not per seed; left out")
    merged["metrics"] = {}
    for col in first["metrics"]:
        if all(col in entry["metrics"] for entry in entries):
            vals = [v for entry in entries for v in entry["metrics"][col]["values"]]
            merged["metrics"][col] = metrics.summarise([np.nan if v is None else v for v in vals])
    return merged


def merge_curves(paths: Sequence[Path], out: Path) -> None:
    loaded = [np.load(p) for p in paths]
    # Curves a folder lacks (one run before a curve was added, e.g. the TCS drop curves) are
    # left out of the merge, said so; the rest must agree in shape.
    keys = [k for k in loaded[0].files if all(k in c.files for c in loaded)]
    partial = sorted({k for c in loaded for k in c.files} - set(keys))
    if partial:
        print(f"{out.name}: leaving out curves not in every folder: {', '.join(partial)}")
    arrays = {}
    for k in keys:
        try:
            arrays[k] = np.concatenate([c[k] for c in loaded], axis=0)
        except ValueError as e:
            shapes = ", ".join(str(c[k].shape) for c in loaded)
            raise ValueError(f"curve {k!r} has shapes {shapes} in {paths}: {e}") from e
    write_npz(out, arrays)


def merge(folders: Sequence[Path], out: Path) -> dict:
    """Merge the results folders into `out` (summary.json and curves); returns the summary."""
    if len(folders) < 2:
        raise ValueError(f"folders: give at least two results folders, got {len(folders)}")
    if any(Path(f).resolve() == Path(out).resolve() for f in folders):
        raise ValueError(f"out: {out} is one of the folders merged; give a new folder")
    summaries = [_load(Path(f)) for f in folders]
    experiments = {s["experiment"] for s in summaries}
    if len(experiments) > 1:
        raise ValueError(f"folders hold different experiments: {sorted(experiments)}")
    names: list[str] = []
    for s in summaries:
        names += [n for n in s["configs"] if n not in names]
    out.mkdir(parents=True, exist_ok=True)
    merged = {
        "experiment": summaries[0]["experiment"],
        "profile": "/".join(dict.fromkeys(s.get("profile", "?") for s in summaries)),
        "machine": summaries[0].get("machine"),
        "configs": {},
    }
    for name in names:
        parts = [
            (Path(f), s["configs"][name], s.get("machine"))
            for f, s in zip(folders, summaries, strict=True)
            if name in s["configs"]
        ]
        if len(parts) < 2:
            print(f"{name}: only in {parts[0][0]}; copied as it is")
        parts.sort(key=lambda p: min(p[1]["seeds"]))
        merged["configs"][name] = merge_entries(name, parts)
        curves = [f / f"{name}_curves.npz" for f, _, _ in parts]
        if all(p.exists() for p in curves):
            merge_curves(curves, out / f"{name}_curves.npz")
        else:
            print(f"{name}: curves missing in some folders; not merged")
    write_json(out / "summary.json", merged)
    return merged


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("folders", nargs="+", type=Path, help="results folders of one experiment")
    ap.add_argument("--out", type=Path, required=True, help="the merged results folder")
    args = ap.parse_args(argv)
    summary = merge(args.folders, args.out)
    module = importlib.import_module(f"experiments.{summary['experiment']}")
    paper = getattr(module, "PAPER", {})
    names = list(summary["configs"])
    report = getattr(module, "report_extras", None)
    driver.finish(summary, names, paper, args.out)
    if report is not None:
        for name in names:
            report(name, summary["configs"][name])
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
