"""The paper's tables at the paper's settings, one seed record per finished seed.

    python -m experiments.campaign --list                  # the tables, columns and settings
    python -m experiments.campaign table1                  # Table 1, both columns, seeds 0-9
    python -m experiments.campaign table2/snn --seeds 3 --first-seed 7      # seeds 7, 8, 9
    python -m experiments.campaign table1 table2 --ray     # seeds as tasks on a local Ray cluster
    python -m experiments.campaign table1 --ray auto       # ... on the running cluster
    python -m experiments.reproduce --from-results results/paper           # the tables

Each TARGET is TABLE or TABLE/COLUMN (`TABLES`): table1/{snn,mlp} (`experiments.grid_nxcsf`),
table2/{snn,mlp} (`experiments.grid_tcs`), table3/{step0.05,step0.005} and its baselines
table3/{snn-xcs-step0.005,mlp-tcs-step0.005} (`experiments.grid_tcs_small_step`),
qlearning/{step0.05,step0.005} (`experiments.grid_qlearning`), mountain_car/snn and khepera/snn.
A column's env, config and trials come from its script's own functions at its paper profile with
no ablation flags, so a column runs what `python -m experiments.<script> --paper` runs.
table3/step0.05 is table2/snn's run (the same settings; the paper's Tables 2 and 3 share it):
asking for it runs, and the tables read, table2/snn's seeds.

Each seed k of a column gives `<out>/<table>/<column>/seed<k>.npz`, a `jaxlcs.Results` file
without the population (docs/results.md has its fields), written by this process when the seed
finishes. A rerun skips every seed whose record exists and loads; a record that does not load, or
one run with other settings, stops the campaign with a ValueError naming the file, so no table
mixes settings. The seeds run in batches of `--batch` (default 1, each seed its own `Run`; a
seed's results do not depend on its batch); a batch checkpoints to `<folder>/seed<k>.ckpt`
(`seed<k>_<l>.ckpt` for a batch of several) every 5 minutes and resumes from it, and the
checkpoint is deleted once its records are written (`--keep-final` keeps it as
`seed<k>.final.ckpt`, to look inside the final populations). Checkpoints are git-ignored; the
records are meant to be committed: stop the campaign at any time, commit the records it has
finished, and a later run (here or elsewhere) goes on with the seeds that have none.

`--ray [ADDRESS]` runs the batches as Ray tasks, all of the targets' batches at once: on a local
cluster started here (the default; its workers get this process's JAX_* / XLA_* environment and
import this checkout) or on the cluster at ADDRESS (`ray.init(address=...)`: "auto", or
"ray://host:10001"; this checkout is shipped as the job's working directory, its results/
and checkpoints left out). This process writes the records as the tasks finish; a task that
fails is reported and the others go on. A task's checkpoint is written where the task runs.
`--task-cpus` / `--task-gpus` are each task's Ray resources. Needs the `ray` extra
(`pip install -e '.[ray]'`).

`--trials`, `--N` and `--max-hidden` are for testing only: with any of them the records go to
`<out>-test` (profile "test" in their meta), never beside the paper's.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from experiments import driver
from experiments.common import machine_info
from jaxlcs import paper
from jaxlcs.results import Results, git_commit

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = Path("results") / "paper"
RECORD = re.compile(r"^seed(\d+)\.npz$")
# What a task ships to a remote Ray cluster leaves out (the records and checkpoints stay here).
RAY_EXCLUDES = ["results/", ".git/", "*.ckpt", ".pytest_cache/", "notebooks/", "*.egg-info/"]


@dataclasses.dataclass(frozen=True)
class Setting:
    """What one column runs for each seed. kind "lcs": an N-XCSF / TCS `Run` (config an
    `XCSFConfig`; env_params None: the env's defaults); kind "qlearning": the tabular Q-learner
    (`jaxlcs.baselines.qlearning.run`, config a `QLearningConfig`, env_params the grid's)."""

    env: str
    config: object
    n_trials: int
    env_params: object = None
    probes: bool = True
    record_every: int | None = 50
    kind: str = "lcs"


@dataclasses.dataclass(frozen=True)
class Table:
    """One of the paper's tables (or result sections) and how its columns are built.

    experiment: the script under experiments/ whose functions give the settings (and the key
    of the paper's numbers in `jaxlcs.paper.NUMBERS`); columns: in the order the report shows them;
    compare: the two columns the paper's t-tests compare (None: no t-test); same_as: column ->
    "table/column" of another table run with the same settings; build(column, N, max_hidden,
    trials): the column's `Setting` (None: the paper profile's value); paper_runs: how many
    runs the paper's means are over, where it says (Sect. 7: ten)."""

    name: str
    title: str
    experiment: str
    columns: tuple[str, ...]
    build: Callable[..., Setting]
    compare: tuple[str, str] | None = None
    same_as: dict = dataclasses.field(default_factory=dict)
    kind: str = "lcs"
    paper_runs: int | None = None  # the runs behind each of the paper's numbers, where it says

    @property
    def paper(self) -> dict:
        """The paper's numbers, metric -> {column: value, "p": p} (`jaxlcs.paper`; the
        Q-learner's by grid step)."""
        return paper.NUMBERS.get(self.experiment, {})


def _from_spec(spec: driver.Spec, profile: dict, trials: int | None) -> Setting:
    return Setting(
        env=spec.env,
        config=spec.config,
        n_trials=trials or profile["trials"],
        env_params=spec.env_params,
        probes=profile.get("probes", True),
    )


def _sizes(profile: dict, n: int | None, max_hidden: int | None) -> tuple[int, int]:
    return n or profile["N"], max_hidden or profile["max_hidden"]


def _table1(column: str, n=None, max_hidden=None, trials=None) -> Setting:
    from experiments import grid_nxcsf

    profile = grid_nxcsf.PROFILES["paper"]
    cfg = grid_nxcsf.make_config(column, *_sizes(profile, n, max_hidden))
    return _from_spec(driver.Spec(column, grid_nxcsf.ENV, cfg), profile, trials)


def _table2(column: str, n=None, max_hidden=None, trials=None) -> Setting:
    from experiments import grid_tcs

    profile = grid_tcs.PROFILES["paper"]
    cfg = grid_tcs.make_config(column, *_sizes(profile, n, max_hidden))
    return _from_spec(driver.Spec(column, grid_tcs.ENV, cfg), profile, trials)


def _table3(column: str, n=None, max_hidden=None, trials=None) -> Setting:
    from experiments import grid_tcs_small_step as small

    profile = small.PROFILES["paper"]
    specs = {s.name: s for s in small.specs(*_sizes(profile, n, max_hidden), baselines=True)}
    return _from_spec(specs[column], profile, trials)


def _mountain_car(column: str, n=None, max_hidden=None, trials=None) -> Setting:
    from experiments import mountain_car

    profile = mountain_car.PROFILES["paper"]
    cfg = mountain_car.make_config(*_sizes(profile, n, max_hidden), net=column)
    return _from_spec(driver.Spec(column, mountain_car.ENV, cfg), profile, trials)


def _khepera(column: str, n=None, max_hidden=None, trials=None) -> Setting:
    from experiments import khepera

    profile = khepera.PROFILES["paper"]
    n, max_hidden = _sizes(profile, n, max_hidden)
    argv = ["--paper", "--net", column, "--N", str(n), "--max-hidden", str(max_hidden)]
    (spec,) = khepera.make_specs(khepera.parser().parse_args(argv))
    return _from_spec(spec, profile, trials)


QLEARNING_STEPS = {"step0.05": 0.05, "step0.005": 0.005}


def _qlearning(column: str, n=None, max_hidden=None, trials=None) -> Setting:
    from experiments import grid_qlearning as q

    args = q.parser().parse_args(["--paper"])
    step = QLEARNING_STEPS[column]
    _, params, cfg = q.make_setting(step, q.options(args), args.probe_max_moves)
    n_trials = trials or q.PROFILES["paper"]["trials"][step]
    return Setting(q.GRIDS[step], cfg, n_trials, params, kind="qlearning", record_every=None)


# Tables 1 and 2: spiking against MLP, t-tested, means of ten runs.
_SNN_MLP = {"columns": ("snn", "mlp"), "compare": ("snn", "mlp"), "paper_runs": 10}
TABLES: dict[str, Table] = {
    t.name: t
    for t in (
        Table(
            "table1",
            "Table 1: spiking vs MLP N-XCSF on the grid world (Sect. 7)",
            "grid_nxcsf",
            build=_table1,
            **_SNN_MLP,
        ),
        Table(
            "table2",
            "Table 2: spiking vs MLP TCS on the grid world (Sect. 8.1)",
            "grid_tcs",
            build=_table2,
            **_SNN_MLP,
        ),
        Table(
            "table3",
            "Table 3: spiking TCS at grid steps 0.05 and 0.005, with the 0.005 baselines "
            "(Sect. 8.2)",
            "grid_tcs_small_step",
            ("step0.05", "step0.005", "snn-xcs-step0.005", "mlp-tcs-step0.005"),
            _table3,
            compare=("step0.05", "step0.005"),
            same_as={"step0.05": "table2/snn"},
            paper_runs=10,
        ),
        Table(
            "qlearning",
            "Tabular Q-learning on the grid world (Sect. 6 and 8.2)",
            "grid_qlearning",
            tuple(QLEARNING_STEPS),
            _qlearning,
            kind="qlearning",
        ),
        Table(
            "mountain_car",
            "Mountain car, spiking TCS (Sect. 8.3)",
            "mountain_car",
            ("snn",),
            _mountain_car,
        ),
        Table("khepera", "Khepera II robot, spiking TCS (Sect. 9)", "khepera", ("snn",), _khepera),
    )
}


def allowed() -> str:
    """Every TABLE/COLUMN, for error messages."""
    return ", ".join(f"{t}/{c}" for t, table in TABLES.items() for c in table.columns)


def parse_target(target: str) -> list[tuple[str, str]]:
    """TABLE or TABLE/COLUMN -> [(table, column), ...]; a ValueError lists what is allowed."""
    table, _, column = target.partition("/")
    if table not in TABLES:
        raise ValueError(
            f"unknown table {table!r} in {target!r}; tables: {', '.join(TABLES)} "
            f"(TABLE or TABLE/COLUMN, one of {allowed()})"
        )
    columns = TABLES[table].columns
    if not column:
        return [(table, c) for c in columns]
    if column not in columns:
        raise ValueError(f"unknown column {column!r} of {table}; its columns: {', '.join(columns)}")
    return [(table, column)]


def setting(
    table: str,
    column: str,
    trials: int | None = None,
    N: int | None = None,
    max_hidden: int | None = None,
) -> Setting:
    """The column's `Setting` at the paper profile (each override None), from its script.
    N and max_hidden do not apply to the Q-learner's columns and leave them as they are."""
    ((table, column),) = parse_target(f"{table}/{column}")
    return TABLES[table].build(column, N, max_hidden, trials)


def resolve(table: str, column: str, **overrides) -> tuple[str, str]:
    """The (table, column) whose records a column reads: its `same_as` column where that runs
    the same settings, else itself."""
    other = TABLES[table].same_as.get(column)
    if other is not None:
        t2, c2 = other.split("/")
        if not differences_between(
            setting(table, column, **overrides), setting(t2, c2, **overrides)
        ):
            return t2, c2
    return table, column


# ------------------------------------------------------------------------------ settings


def _as_dict(obj) -> dict:
    return {} if obj is None else driver.as_json(obj)


def setting_dicts(s: Setting) -> dict:
    """What a record must share with a setting to count as one of its seeds, as plain dicts
    (the LIF kernel choice does not count: `driver.EXECUTION_FIELDS`)."""
    params = _default_params(s.env) if s.env_params is None else s.env_params
    if s.kind == "lcs":
        config, env, env_params, n_trials, _ = driver._settings(
            s.config, s.env, params, s.n_trials, []
        )
    else:
        config, env, env_params, n_trials = _as_dict(s.config), s.env, _as_dict(params), s.n_trials
    return {
        "config": config,
        "env": env,
        "env_params": env_params,
        "n_trials": n_trials,
        "probes": s.probes,
        "record_every": s.record_every,
        "kind": s.kind,
    }


def _default_params(env: str):
    import envs

    return envs.make(env)[1]


def record_dicts(meta: dict) -> dict:
    """`setting_dicts` of a record's meta (a config or env-param field the record predates
    counts as its default, as `driver.entry_settings`)."""
    kind = meta.get("kind", "lcs")
    if kind == "lcs":
        config, env, env_params, n_trials, _ = driver.entry_settings({**meta, "seeds": []})
    else:
        config, env, env_params = meta.get("config"), meta.get("env"), meta.get("env_params")
        n_trials = meta.get("n_trials")
    return {
        "config": config,
        "env": env,
        "env_params": env_params,
        "n_trials": n_trials,
        "probes": meta.get("probes", True),
        "record_every": meta.get("record_every"),
        "kind": kind,
    }


def _diff(have: dict, want: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(have) | set(want), key=str):
        a, b = have.get(k), want.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _diff(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k} ({a!r}, not {b!r})")
    return out


def differences(meta: dict, s: Setting) -> list[str]:
    """How a record (its meta) differs from setting `s`: e.g. ["config.N (60, not 20000)"];
    [] when it is one of its seeds."""
    return _diff(record_dicts(meta), setting_dicts(s))


def differences_between(a: Setting, b: Setting) -> list[str]:
    return _diff(setting_dicts(a), setting_dicts(b))


# ------------------------------------------------------------------------------ records


def record_path(folder: Path, seed: int) -> Path:
    return Path(folder) / f"seed{seed}.npz"


def record_seeds(folder: Path) -> list[int]:
    """The seeds with a record file in a column's folder, in order."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(int(m.group(1)) for f in folder.iterdir() if (m := RECORD.match(f.name)))


def load_record(path: Path, expect: dict | None = None) -> Results:
    """One seed record; a ValueError names the file when it does not load, holds another seed
    than its name says, or (`expect`: {"table", "column"}) belongs to another column."""
    path = Path(path)
    try:
        res = Results.load(path)
    except ValueError as e:
        raise ValueError(
            f"seed record {path} is corrupt or not a record ({e}); delete it to rerun that seed"
        ) from None
    m = RECORD.match(path.name)
    if m is None or res.seeds.tolist() != [int(m.group(1))]:
        raise ValueError(
            f"seed record {path} holds seeds {res.seeds.tolist()}; a seed<k>.npz holds seed k alone"
        )
    extra = res.meta.get("extra") or {}
    for key, want in (expect or {}).items():
        if key in extra and extra[key] != want:
            raise ValueError(
                f"seed record {path} is of {key} {extra[key]!r}, not {want!r}: it is in the "
                "wrong folder"
            )
    return res


@dataclasses.dataclass(frozen=True)
class Column:
    """One folder of seed records: its table and column names (for the records' meta), the
    setting its seeds run, and the folder."""

    table: str
    column: str
    setting: Setting
    folder: Path

    @property
    def name(self) -> str:
        return f"{self.table}/{self.column}"


def finished(col: Column, seed: int) -> bool:
    """Whether the seed has a record of this setting; a record that does not load or was run
    with other settings raises ValueError (the campaign never overwrites a record)."""
    path = record_path(col.folder, seed)
    if not path.exists():
        return False
    res = load_record(path, {"table": col.table, "column": col.column})
    diff = differences(res.meta, col.setting)
    if diff:
        raise ValueError(
            f"seed record {path} was run with other settings than {col.name} runs now: "
            f"{'; '.join(diff)}. Move it (or the column's folder) away to rerun the seed"
        )
    return True


@dataclasses.dataclass(frozen=True)
class Batch:
    col: Column
    seeds: tuple[int, ...]

    @property
    def checkpoint(self) -> Path:
        return self.col.folder / f"seed{'_'.join(map(str, self.seeds))}.ckpt"

    @property
    def label(self) -> str:
        return f"{self.col.name} seed{'s' if len(self.seeds) > 1 else ''} " + ", ".join(
            map(str, self.seeds)
        )


def plan(columns: Sequence[Column], seeds: Sequence[int], batch: int = 1) -> list[Batch]:
    """The batches of at most `batch` seeds that still need running, column by column."""
    if batch < 1:
        raise ValueError(f"--batch must be at least 1, got {batch}")
    out = []
    for col in columns:
        todo = [s for s in seeds if not finished(col, s)]
        done = len(seeds) - len(todo)
        print(f"{col.name}: {done} of {len(seeds)} seeds finished earlier, {len(todo)} to run")
        out += [Batch(col, tuple(todo[i : i + batch])) for i in range(0, len(todo), batch)]
    return out


# ------------------------------------------------------------------------------ running


def _machine() -> dict:
    return {k: v for k, v in machine_info().items() if k != "command"}


def run_batch(
    s: Setting, seeds: Sequence[int], checkpoint: str | None, progress: bool, desc: str = ""
) -> Results:
    """Run one batch of seeds of a setting, resuming from `checkpoint` where it exists; the
    batch's Results without populations, the machine it ran on in meta["extra"]. A Ray task
    runs this same function."""
    seeds = [int(x) for x in seeds]
    if s.kind == "qlearning":
        res = _run_qlearning(s, seeds, progress, desc)
    else:
        import jaxlcs

        res = jaxlcs.train(
            s.env,
            s.env_params,
            s.config,
            seeds,
            s.n_trials,
            probes=s.probes,
            record_every=s.record_every,
            progress=progress,
            checkpoint=checkpoint,
            population=False,
        )
    res.meta["extra"] = {"machine": _machine()}
    return res


def _run_qlearning(s: Setting, seeds: list[int], progress: bool, desc: str) -> Results:
    import envs
    from experiments.grid_qlearning import CHUNK_TRIALS
    from jaxlcs.baselines import qlearning

    env, _ = envs.make(s.env)
    start = time.perf_counter()
    with tqdm(total=s.n_trials, desc=desc or s.env, unit="trial", disable=not progress) as bar:
        res = qlearning.run(
            seeds, env, s.env_params, s.config, s.n_trials, CHUNK_TRIALS, bar.update
        )
    curves = {
        f.name: np.asarray(getattr(res.curves, f.name)) for f in dataclasses.fields(res.curves)
    }
    steps = sum(int(curves[k].sum()) for k in ("explore_steps", "exploit_steps", "probe_steps"))
    meta = {
        "kind": "qlearning",
        "env": s.env,
        "env_params": _as_dict(s.env_params),
        "config": _as_dict(s.config),
        "n_trials": s.n_trials,
        "record_every": s.record_every,
        "probes": True,
        "steps_taken": steps,
        "wall_time": time.perf_counter() - start,
        "commit": git_commit(),
    }
    scalars = {"stability": np.asarray(res.stability), "stabilised": np.asarray(res.stabilised)}
    return Results(meta=meta, seeds=np.asarray(seeds), curves=curves, scalars=scalars)


def qlearning_result(res: Results):
    """A Q-learning record as the `QLearningResult` `experiments.grid_qlearning` summarises
    (no final tables: q is None)."""
    from jaxlcs.baselines import qlearning

    record = qlearning.PairRecord(
        **{f.name: res.curves[f.name] for f in dataclasses.fields(qlearning.PairRecord)}
    )
    return qlearning.QLearningResult(
        seeds=res.seeds,
        curves=record,
        q=None,
        stability=res.scalars["stability"],
        stabilised=res.scalars["stabilised"],
    )


def write_records(
    b: Batch, res: Results, extra: dict, commit: str | None, keep_final: bool = False
) -> list[Path]:
    """Save each seed of a finished batch as its record (meta: the campaign's `extra`, the
    table and column, the batch's seeds; `commit` where not None), then drop the batch's
    checkpoint (or keep it as .final.ckpt)."""
    paths = []
    machine = (res.meta.get("extra") or {}).get("machine")
    for seed in b.seeds:
        one = res.seed(seed)
        one.meta["extra"] = {
            **extra,
            "table": b.col.table,
            "column": b.col.column,
            "batch": list(b.seeds),
            "machine": machine,
        }
        if commit is not None:
            one.meta["commit"] = commit
        paths.append(one.save(record_path(b.col.folder, seed), population=False))
    if b.checkpoint.exists():
        if keep_final:
            os.replace(b.checkpoint, b.checkpoint.with_suffix(".final.ckpt"))
        else:
            b.checkpoint.unlink()
    return paths


def _local_env() -> dict:
    """What a local Ray worker needs to compute as this process does: this checkout on its
    path and this process's JAX / XLA settings."""
    env = {k: v for k, v in os.environ.items() if k.startswith(("JAX_", "XLA_"))}
    path = os.environ.get("PYTHONPATH")
    env["PYTHONPATH"] = str(REPO_ROOT) + (os.pathsep + path if path else "")
    return env


def _ray(address: str | None):
    """The ray module, connected: to `address` ("local" or None: a local cluster started
    here), or to the cluster this process is already connected to. Returns (ray, started
    here, per-task runtime env)."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--ray needs the ray package: pip install -e '.[ray]' (or pip install ray)"
        ) from None
    if ray.is_initialized():
        return ray, False, {"env_vars": _local_env()}
    if address in (None, "local"):
        ray.init(runtime_env={"env_vars": _local_env()})
        return ray, True, None
    ray.init(address=address, runtime_env={"working_dir": str(REPO_ROOT), "excludes": RAY_EXCLUDES})
    return ray, True, None


def run_batches(
    batches: Sequence[Batch],
    extra: dict | None = None,
    ray_address: str | None = None,
    use_ray: bool = False,
    progress: bool = True,
    keep_final: bool = False,
    task_cpus: float = 1,
    task_gpus: float = 0,
) -> list[Path]:
    """Run the batches (in this process one after the other, or as Ray tasks with `use_ray`),
    writing each seed's record as its batch finishes. Returns the records written. Under Ray a
    failed task is reported, the others go on, and a RuntimeError names the failures at the
    end."""
    extra = dict(extra or {})
    commit = git_commit()
    written: list[Path] = []
    if not use_ray:
        for i, b in enumerate(batches, 1):
            print(f"batch {i} of {len(batches)}: {b.label}", flush=True)
            b.col.folder.mkdir(parents=True, exist_ok=True)
            res = run_batch(b.col.setting, b.seeds, str(b.checkpoint), progress, b.label)
            written += write_records(b, res, extra, commit, keep_final)
        return written
    if not batches:
        return written
    ray, started, task_env = _ray(ray_address)
    try:
        task = ray.remote(run_batch).options(
            num_cpus=task_cpus,
            num_gpus=task_gpus,
            max_retries=0,
            **({"runtime_env": task_env} if task_env else {}),
        )
        refs = {}
        for b in batches:
            b.col.folder.mkdir(parents=True, exist_ok=True)
            ref = task.remote(
                b.col.setting, list(b.seeds), str(b.checkpoint.resolve()), False, b.label
            )
            refs[ref] = b
        failed = []
        bar = tqdm(
            total=sum(len(b.seeds) for b in batches),
            desc="seeds",
            unit="seed",
            disable=not progress,
        )
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                b = refs[ref]
                try:
                    res = ray.get(ref)
                except Exception as e:  # a task's error: report it, keep the others
                    failed.append(f"{b.label}: {type(e).__name__}: {e}")
                    print(f"{b.label}: failed: {e}", flush=True)
                    continue
                written += write_records(b, res, extra, commit, keep_final)
                bar.update(len(b.seeds))
                bar.write(f"{b.label}: finished, records written")
        bar.close()
    finally:
        if started:
            ray.shutdown()
    if failed:
        raise RuntimeError(f"{len(failed)} Ray task(s) failed: " + "; ".join(failed))
    return written


# ------------------------------------------------------------------------------ command line


def columns_for(targets: Sequence[str], out: Path, **overrides) -> list[Column]:
    """The folders the targets run into (a `same_as` column runs as its twin; repeats once)."""
    pairs = [p for t in targets for p in parse_target(t)]
    cols: dict[tuple[str, str], Column] = {}
    for table, column in pairs:
        t2, c2 = resolve(table, column, **overrides)
        if (t2, c2) != (table, column):
            print(f"{table}/{column} runs the same settings as {t2}/{c2}: running that")
        if (t2, c2) not in cols:
            cols[(t2, c2)] = Column(t2, c2, setting(t2, c2, **overrides), Path(out) / t2 / c2)
    return list(cols.values())


def describe(s: Setting) -> str:
    if s.kind == "qlearning":
        return f"{s.env}, Q-learning alpha {s.config.alpha:g}, {s.n_trials} trials"
    c = s.config
    tcs = f", TCS timeout {c.timeout}" if c.tcs else ""
    return f"{s.env}, {c.net} N={c.N}, max_hidden {c.max_hidden}{tcs}, {s.n_trials} trials"


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("targets", nargs="*", metavar="TABLE[/COLUMN]", help=f"one of {allowed()}")
    ap.add_argument("--list", action="store_true", help="list the tables and columns, run nothing")
    ap.add_argument("--seeds", type=int, default=10, help="seeds per column (default 10)")
    ap.add_argument("--first-seed", type=int, default=0, dest="first_seed")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"default {DEFAULT_OUT}")
    ap.add_argument("--batch", type=int, default=1, help="seeds per Run / Ray task (default 1)")
    ap.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="run the batches as Ray tasks: a local cluster (default) or ray.init(address=...)",
    )
    ap.add_argument("--task-cpus", type=float, default=1, dest="task_cpus")
    ap.add_argument("--task-gpus", type=float, default=0, dest="task_gpus")
    ap.add_argument(
        "--keep-final",
        action="store_true",
        dest="keep_final",
        help="keep each batch's final checkpoint as seed<k>.final.ckpt",
    )
    ap.add_argument("--no-progress", action="store_true")
    test = ap.add_argument_group("testing only (the records go to <out>-test)")
    test.add_argument("--trials", type=int)
    test.add_argument("--N", type=int)
    test.add_argument("--max-hidden", type=int, dest="max_hidden")
    return ap


def main(argv: list[str] | None = None) -> list[Path]:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser().parse_intermixed_args(argv)  # targets may follow options
    if args.list:
        for name, t in TABLES.items():
            print(f"{name}: {t.title}")
            for c in t.columns:
                twin = t.same_as.get(c)
                print(
                    f"  {name}/{c}: {describe(setting(name, c))}" + (f" (= {twin})" if twin else "")
                )
        return []
    if not args.targets:
        raise ValueError(f"name at least one TABLE[/COLUMN]: {allowed()} (or --list)")
    if args.seeds < 1 or args.first_seed < 0:
        raise ValueError(
            f"--seeds must be >= 1 and --first-seed >= 0, got {args.seeds}, {args.first_seed}"
        )
    overrides = {k: getattr(args, k) for k in ("trials", "N", "max_hidden")}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    out, profile = args.out, "paper"
    if overrides:
        out, profile = Path(f"{args.out}-test"), "test"
        print(f"test overrides {overrides}: the records go to {out}, not beside the paper's")
    columns = columns_for(args.targets, out, **overrides)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    batches = plan(columns, list(seeds), args.batch)
    extra = {
        "profile": profile,
        "command": " ".join(["python -m experiments.campaign", *argv]),
        "started": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    written = run_batches(
        batches,
        extra,
        args.ray,
        args.ray is not None,
        not args.no_progress,
        args.keep_final,
        args.task_cpus,
        args.task_gpus,
    )
    print(f"{len(written)} seed records written under {out}")
    return written


if __name__ == "__main__":
    main(sys.argv[1:])
