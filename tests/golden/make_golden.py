"""Write the golden runs that pin the engine's results (issue "Paper scale in minutes").

    python tests/golden/make_golden.py            # rewrites tests/golden/<case>.{json,npz}

Each case is a short run of one configuration: SNN, MLP, SNN-TCS and MLP-TCS on the grid world,
and SNN-TCS on mountain car. Its file pair holds everything needed to rerun it and compare:

- `<case>.json`: the environment's name and parameters, the `XCSFConfig` written out in full
  (every field, so that a change of defaults elsewhere does not move the case), the seeds, the
  trial count, the record interval, whether probes run, and the commit that wrote it;
- `<case>.npz`: every per-seed curve (`curve/<seed index>/<name>`) and every leaf of the final
  population (`pop/<path>`), plus the run's step count.

`tests/jaxlcs/test_golden.py` reruns each case with today's engine and requires the same
arrays bit for bit. Rewrite the files only when a change is meant to change results, and say so
in the commit.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np

from jaxlcs.config import XCSFConfig
from jaxlcs.runner import Run

HERE = Path(__file__).resolve().parent
GRID_TCS = {"tcs": True, "phi": 0.45, "rho": 0.005, "timeout": 20}
CASES = {
    "grid-snn": ("gridworld", {"net": "snn"}),
    "grid-mlp": ("gridworld", {"net": "mlp"}),
    "grid-snn-tcs": ("gridworld", {"net": "snn", **GRID_TCS}),
    "grid-mlp-tcs": ("gridworld", {"net": "mlp", **GRID_TCS}),
    "mountain-car-snn-tcs": (
        "mountain-car",
        {"net": "snn", "tcs": True, "phi": 0.45, "rho": 0.005, "timeout": 200},
    ),
}
COMMON = {"N": 200, "max_hidden": 6}
SEEDS = [0, 1]
N_TRIALS = 30
RECORD_EVERY = 10


def case_spec(name: str) -> dict:
    env, fields = CASES[name]
    config = XCSFConfig(**{**COMMON, **fields})
    return {
        "case": name,
        "env": env,
        "config": dataclasses.asdict(config),
        "seeds": SEEDS,
        "n_trials": N_TRIALS,
        "record_every": RECORD_EVERY,
        "probes": env == "gridworld",
    }


def run_spec(spec: dict) -> tuple[Run, dict]:
    """Run a case from its spec (the config as written, env params as stored when given)."""
    import envs

    def tuples(d: dict) -> dict:  # JSON gives lists where the dataclasses hold tuples
        return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}

    config = XCSFConfig(**tuples(spec["config"]))
    _, params = envs.make(spec["env"])
    if "env_params" in spec:
        params = params.replace(**tuples(spec["env_params"]))
    run = Run(
        spec["env"],
        config,
        seeds=spec["seeds"],
        n_trials=spec["n_trials"],
        record_every=spec["record_every"],
        probes=spec["probes"],
        env_params=params,
    )
    return run, run.run(progress=False)


def arrays_of(run: Run, results: dict) -> dict[str, np.ndarray]:
    """The arrays a golden case pins: curves per seed, final population leaves, step count."""
    out = {"steps_taken": np.asarray(results["steps_taken"])}
    for i, seed in enumerate(results["seeds"]):
        for k, v in seed["curves"].items():
            out[f"curve/{i}/{k}"] = np.asarray(v)
    leaves = jax.tree_util.tree_flatten_with_path(jax.device_get(run.state.pop))[0]
    for path, leaf in leaves:
        name = jax.tree_util.keystr(path)
        if not name.startswith(".cache"):  # derived from the networks (Population.cache)
            out["pop/" + name] = np.asarray(leaf)
    return out


def main() -> None:
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE
    ).stdout.strip()
    names = sys.argv[1:] or list(CASES)
    for name in names:
        spec = case_spec(name)
        run, results = run_spec(spec)
        spec["env_params"] = dataclasses.asdict(run.env_params)
        spec["commit"] = commit
        (HERE / f"{name}.json").write_text(json.dumps(spec, indent=1, sort_keys=True) + "\n")
        np.savez_compressed(HERE / f"{name}.npz", **arrays_of(run, results))
        print(name, "steps", results["steps_taken"])


if __name__ == "__main__":
    main()
