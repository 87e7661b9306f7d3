"""What a run gives back: every curve as an [S, T] array, per-seed final figures, and optionally
the final populations, with a save/load format that numpy and json alone can read.

File format (`FORMAT`, version `VERSION`): one numpy `.npz` archive (no pickles: it is read with
`allow_pickle=False`) holding

- `meta.json`: a uint8 array of UTF-8 JSON bytes: {"format", "version", "env", "env_params",
  "config", "n_trials", "record_every", "probes", "probe_rule", "unjittered_opt", "steps_taken",
  "wall_time", "commit", ...} (free-form extras go in "extra");
- `seeds`: int64 [S];
- `curve/<name>`: one [S, T] array per curve of `runner.Run.results()` (per-trial curves: T is the
  number of trials of that kind; `stats_trial` and the population statistics: T is the number of
  recordings, one every `record_every` explore + exploit trials and after the last);
- `scalar/<name>`: one [S] array per per-seed figure (time to stability by each probe rule,
  whether each seed stabilised, counters, `final_<stat>` for each population statistic);
- `pop/<leaf path>`: with `population=True`, the final population's leaves, [S, C, ...].

A file this module cannot read (not an npz, no `meta.json`, another format or version, a missing
array) raises ValueError naming the file and what to do.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jaxlcs import metrics

FORMAT = "jaxlcs.results"
VERSION = 1
_META = "meta.json"


def git_commit(cwd: str | os.PathLike | None = None) -> str | None:
    """The checkout's HEAD commit (with "-dirty" when tracked files changed), or None."""
    cwd = Path(__file__).resolve().parent if cwd is None else cwd
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("-dirty" if dirty else "")


def _jsonable(obj):
    """Dataclasses, numpy scalars and arrays as plain JSON values (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = dataclasses.asdict(obj)
    return json.loads(json.dumps(obj, default=lambda o: np.asarray(o).tolist()))


def _leaf_name(path) -> str:
    import jax

    return "/".join(
        str(getattr(k, "name", getattr(k, "key", getattr(k, "idx", k)))) for k in path
    ) or jax.tree_util.keystr(path)


def population_arrays(pop) -> dict[str, np.ndarray]:
    """A `Population` pytree's leaves as {path: numpy array}, its evaluation cache left out."""
    import jax

    leaves = jax.tree_util.tree_flatten_with_path(jax.device_get(pop))[0]
    out = {}
    for path, leaf in leaves:
        name = _leaf_name(path)
        if name == "cache" or name.startswith("cache/"):
            continue
        out[name] = np.asarray(leaf)
    return out


@dataclasses.dataclass
class Results:
    """S seeds of one experiment. `curves[name]` is [S, T]; `scalars[name]` is [S];
    `population` (or None) maps a leaf path of the final `Population` to [S, C, ...]; `meta` holds
    the settings (env, env params, config as dicts), the commit and the wall time."""

    meta: dict
    seeds: np.ndarray
    curves: dict[str, np.ndarray]
    scalars: dict[str, np.ndarray]
    population: dict[str, np.ndarray] | None = None

    def __post_init__(self):
        self.seeds = np.asarray(self.seeds, np.int64).reshape(-1)
        s = len(self.seeds)
        for kind, arrays in (("curve", self.curves), ("scalar", self.scalars)):
            for name, a in arrays.items():
                if np.ndim(a) < 1 or np.shape(a)[0] != s:
                    raise ValueError(
                        f"{kind} {name!r} must have a leading seed axis of {s}, got shape "
                        f"{np.shape(a)}"
                    )

    # ------------------------------------------------------------------ building

    @classmethod
    def from_run(cls, run, population: bool = True, extra: dict | None = None) -> Results:
        """The results of a `runner.Run` (every seed's curves stacked into [S, T])."""
        res = run.results()
        pop = population_arrays(run.state.pop) if population else None
        return cls.from_dict(res, population=pop, extra=extra)

    @classmethod
    def from_dict(
        cls, res: dict, population: dict | None = None, extra: dict | None = None
    ) -> Results:
        """From `Run.results()`'s dict of per-seed dicts."""
        per_seed = res["seeds"]
        if not per_seed:
            raise ValueError("results hold no seed")
        curves = {}
        for name in per_seed[0]["curves"]:
            rows = [np.asarray(p["curves"][name]) for p in per_seed]
            lengths = {len(r) for r in rows}
            if len(lengths) != 1:
                raise ValueError(
                    f"curve {name!r} has different lengths over the seeds ({sorted(lengths)}): "
                    "stack only runs whose seeds all finished the same trials"
                )
            curves[name] = np.stack(rows)
        scalars: dict[str, np.ndarray] = {}
        skip = {"seed", "curves", "final"}
        for name in per_seed[0]:
            if name not in skip:
                scalars[name] = np.asarray([p[name] for p in per_seed])
        for name in per_seed[0]["final"]:
            scalars[f"final_{name}"] = np.asarray([p["final"][name] for p in per_seed], float)
        meta = {k: v for k, v in res.items() if k != "seeds"}
        meta.setdefault("commit", git_commit())
        if extra:
            meta["extra"] = extra
        return cls(
            meta=_jsonable(meta),
            seeds=np.asarray([p["seed"] for p in per_seed]),
            curves=curves,
            scalars=scalars,
            population=population,
        )

    def to_dict(self) -> dict:
        """The inverse of `from_dict`: `Run.results()`'s layout, the settings of `meta` with
        "seeds" a list of per-seed dicts ({"seed", "curves": {name: [T]}, "final": {stat: value},
        and every other scalar by name, as Python numbers}), for code written against
        `Run.results()` (`experiments.driver.per_seed_metrics`)."""
        meta = {k: v for k, v in self.meta.items() if k not in ("format", "version")}
        final = {k: k[len("final_") :] for k in self.scalars if k.startswith("final_")}
        per_seed = []
        for i, seed in enumerate(self.seeds.tolist()):
            one = {"seed": seed, "curves": {k: v[i] for k, v in self.curves.items()}}
            one["final"] = {stat: float(self.scalars[k][i]) for k, stat in final.items()}
            one.update({k: v[i].item() for k, v in self.scalars.items() if k not in final})
            per_seed.append(one)
        return {**meta, "seeds": per_seed}

    # ------------------------------------------------------------------ views

    def __len__(self) -> int:
        return len(self.seeds)

    @property
    def n_seeds(self) -> int:
        return len(self.seeds)

    @property
    def config(self):
        """The run's `XCSFConfig`."""
        from jaxlcs.config import XCSFConfig

        fields = {f.name for f in dataclasses.fields(XCSFConfig)}
        cfg = {k: v for k, v in self.meta["config"].items() if k in fields}
        for f in dataclasses.fields(XCSFConfig):
            if f.name in cfg and isinstance(cfg[f.name], list):
                cfg[f.name] = tuple(cfg[f.name])
        return XCSFConfig(**cfg)

    @property
    def final(self) -> dict[str, np.ndarray]:
        """The final population statistics, {stat: [S]}."""
        return {k[6:]: v for k, v in self.scalars.items() if k.startswith("final_")}

    def final_mean(self, curve: str = "exploit_steps") -> np.ndarray:
        """[S]: the mean of a curve over its last 10% of trials (`metrics.final_mean`, the
        paper's 'final', as the tables take it)."""
        return metrics.final_mean(self.curves[curve])

    def seed(self, seed: int) -> Results:
        """One seed's results (by seed number), as a Results of S = 1."""
        hits = np.flatnonzero(self.seeds == seed)
        if len(hits) == 0:
            raise ValueError(f"seed {seed} is not in these results (seeds {self.seeds.tolist()})")
        return self.select(hits[:1])

    def select(self, index) -> Results:
        """The seeds at `index` (positions, not seed numbers)."""
        idx = np.atleast_1d(np.asarray(index))
        pop = None
        if self.population is not None:
            pop = {k: v[idx] for k, v in self.population.items()}
        return Results(
            meta=dict(self.meta),
            seeds=self.seeds[idx],
            curves={k: v[idx] for k, v in self.curves.items()},
            scalars={k: v[idx] for k, v in self.scalars.items()},
            population=pop,
        )

    @classmethod
    def concat(cls, parts: Sequence[Results]) -> Results:
        """Seeds of one experiment run apart (or loaded from one file per seed) as one Results.

        The parts must share their settings (env, params, config, trials) and curve shapes; the
        wall times add up, and commits that differ are kept as a list."""
        if not parts:
            raise ValueError("concat needs at least one Results")
        first = parts[0]
        keys = ("env", "env_params", "config", "n_trials", "record_every", "probes")
        for p in parts[1:]:
            for k in keys:
                if p.meta.get(k) != first.meta.get(k):
                    raise ValueError(
                        f"cannot concatenate results with different {k!r}: "
                        f"{first.meta.get(k)!r} vs {p.meta.get(k)!r}"
                    )
        seeds = np.concatenate([p.seeds for p in parts])
        if len(set(seeds.tolist())) != len(seeds):
            raise ValueError(f"seeds repeat across the parts: {seeds.tolist()}")
        meta = dict(first.meta)
        meta["wall_time"] = float(sum(p.meta.get("wall_time") or 0.0 for p in parts))
        meta["steps_taken"] = int(sum(p.meta.get("steps_taken") or 0 for p in parts))
        commits = sorted({str(p.meta.get("commit")) for p in parts})
        meta["commit"] = commits[0] if len(commits) == 1 else commits

        def cat(name: str, kind: str):
            have = [name in getattr(p, kind) for p in parts]
            if not all(have):
                raise ValueError(f"{kind} {name!r} is missing from some of the parts")
            return np.concatenate([getattr(p, kind)[name] for p in parts])

        pop = None
        if all(p.population is not None for p in parts):
            pop = {k: np.concatenate([p.population[k] for p in parts]) for k in first.population}
        return cls(
            meta=meta,
            seeds=seeds,
            curves={k: cat(k, "curves") for k in first.curves},
            scalars={k: cat(k, "scalars") for k in first.scalars},
            population=pop,
        )

    # ------------------------------------------------------------------ files

    def save(self, path: str | os.PathLike, population: bool = True) -> Path:
        """Write the results to `path` (an .npz; written to a temporary file, then renamed)."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"results file {path} must end in .npz")
        meta = {**self.meta, "format": FORMAT, "version": VERSION}
        arrays = {_META: np.frombuffer(json.dumps(meta).encode(), np.uint8)}
        arrays["seeds"] = self.seeds
        arrays.update({f"curve/{k}": np.asarray(v) for k, v in self.curves.items()})
        arrays.update({f"scalar/{k}": np.asarray(v) for k, v in self.scalars.items()})
        if population and self.population is not None:
            arrays.update({f"pop/{k}": np.asarray(v) for k, v in self.population.items()})
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Results:
        """Read a file written by `save`; anything else raises ValueError naming the file."""
        path = Path(path)
        hint = "it is not a jaxlcs results file (write one with Results.save)"
        if not path.is_file():
            raise ValueError(f"results file {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
            raise ValueError(f"cannot read {path}: {hint} or it is corrupt ({e})") from None
        if _META not in arrays:
            raise ValueError(f"{path} has no {_META}: {hint}")
        try:
            meta = json.loads(arrays.pop(_META).tobytes().decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: its {_META} is not valid JSON ({e}): {hint}") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError(f"{path} is not in format {FORMAT!r}: {hint}")
        if meta.get("version") != VERSION:
            raise ValueError(
                f"{path} is {FORMAT} version {meta.get('version')!r}; this jaxlcs reads version "
                f"{VERSION}: rerun the experiment or load it with the jaxlcs that wrote it "
                f"(commit {meta.get('commit')})"
            )
        if "seeds" not in arrays:
            raise ValueError(f"{path} has no seeds array: {hint} or it is truncated")

        def group(prefix: str) -> dict[str, np.ndarray]:
            n = len(prefix)
            return {k[n:]: v for k, v in arrays.items() if k.startswith(prefix)}

        pop = group("pop/") or None
        try:
            return cls(
                meta=meta,
                seeds=arrays["seeds"],
                curves=group("curve/"),
                scalars=group("scalar/"),
                population=pop,
            )
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
