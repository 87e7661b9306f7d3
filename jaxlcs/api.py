"""`jaxlcs.train`: run an XCSF / TCS learner on an environment for some seeds, get `Results`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from jaxlcs.config import XCSFConfig
from jaxlcs.results import Results
from jaxlcs.runner import Run, resolve_env


def train(
    env,
    env_params=None,
    config: XCSFConfig | None = None,
    seeds: int | Sequence[int] = 1,
    trials: int = 2000,
    *,
    probes: bool = True,
    record_every: int = 50,
    progress: bool = True,
    checkpoint: str | os.PathLike | None = None,
    population: bool = True,
    devices: int | None = None,
) -> Results:
    """Train one learner per seed, all seeds batched in one compiled loop, and return their
    `Results` ([S, T] curves, final statistics, final populations).

    env: a registered name (`envs.known()`), an env object with gymnax's `reset(key, params)` /
    `step(key, state, action, params)`, `num_actions` (at most 4) and `obs_size`
    (`envs.base.Environment`), or a gymnax environment as `gymnax.make` returns it. The paper's
    extras (probe starts, optimal steps, bumps) are optional protocols (`envs.base`).
    env_params: the env's params (default its `default_params`; for a gymnax env its params).
    config: an `XCSFConfig` (default: the paper's, N = 20000 spiking classifiers).
    seeds: how many (seeds 0..S-1) or which. trials: explore + exploit trials per seed (the
    paper's 20000); with probes (where the env has `reset_probe`) a probe follows each exploit
    trial. record_every: trials between recordings of the population's statistics.
    checkpoint: a file the run saves itself to every 5 minutes and at the end; if it exists, the
    run resumes from it (the same results as an uninterrupted run). population: keep the final
    populations in the results. devices: see `Run`.
    """
    config = XCSFConfig() if config is None else config
    seeds = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must be a positive count or a non-empty list of seeds")
    run = None
    if checkpoint is not None and Path(checkpoint).exists():
        run = Run.load(checkpoint, env=None if isinstance(env, str) else resolve_env(env)[1])
        want = (run.config, run.seeds, run.n_trials)
        if want != (config, seeds, trials):
            raise ValueError(
                f"checkpoint {checkpoint} is of another run (config, seeds or trials differ); "
                "remove it or pass that run's settings"
            )
    if run is None:
        run = Run(env, config, seeds, trials, record_every, probes, env_params, devices)
    run.run(progress=progress, checkpoint=checkpoint)
    return Results.from_run(run, population=population)
