"""Spiking vs MLP N-XCSF on the noisy continuous grid world (paper Sect. 7, Table 1).

    python -m experiments.grid_nxcsf --quick              # minutes on 2 CPU cores
    python -m experiments.grid_nxcsf --paper --net both   # N = 20000, 20000 trials, 10 seeds
    python -m experiments.grid_nxcsf --quick --mutation-scale both  # both weight-step readings
    python -m experiments.grid_nxcsf --quick --eps0 both            # both eps0 readings (SPEC 8.1)
    python -m experiments.grid_nxcsf --quick --snn-input both  # SPEC 2.4 and an input ablation

Each network kind runs as one batched `jaxlcs.runner.Run` over all seeds. A run checkpoints to
`<out>/<net>.ckpt` as it goes and resumes from there when restarted; a finished kind is stored in
`<out>/summary.json`, `<out>/<net>_curves.npz` and `<out>/<net>.final.ckpt` (its final
populations) and skipped on a rerun (unless --force). The loop is `experiments.driver`'s.
"""

from __future__ import annotations

import sys

from experiments import driver
from experiments.common import add_reading_options, experiment_parser, reading_variants
from experiments.driver import per_seed_metrics, save_curves, summarise_config  # noqa: F401
from jaxlcs import paper
from jaxlcs.config import XCSFConfig
from jaxlcs.runner import Run  # noqa: F401 - tests build runs of this experiment

ENV = "gridworld"
PROFILES = {
    # Small enough for minutes on 2 cores, large enough that exploit steps fall well below random.
    "quick": {"N": 300, "trials": 600, "seeds": 2, "max_hidden": 6},
    "paper": {"N": 20000, "trials": 20000, "seeds": 10, "max_hidden": 16},
}
# Paper Table 1 (means of 10 runs) and its p-values for SNN vs MLP.
PAPER = paper.TABLE1
NAMES = ("mlp", "snn")


def table(summary: dict) -> str:
    return driver.table(summary, NAMES, PAPER)


def make_config(net: str, n: int, max_hidden: int, **overrides) -> XCSFConfig:
    """The paper's parameters (XCSFConfig defaults) at population size n, with `overrides` (the
    [A] readings an option selects)."""
    return XCSFConfig(net=net, N=n, max_hidden=max_hidden, **overrides)


def main(argv: list[str] | None = None) -> dict:
    ap = experiment_parser(
        __doc__, "the quick profile", "N=20000, 20000 trials, 10 seeds", population=True
    )
    ap.add_argument("--net", choices=["snn", "mlp", "both"], default="both")
    add_reading_options(ap)
    args = ap.parse_args(argv)
    _, profile = driver.profile_of(args, PROFILES)
    nets = ["snn", "mlp"] if args.net == "both" else [args.net]
    n = args.N or profile["N"]
    max_hidden = args.max_hidden or profile["max_hidden"]
    specs = [
        driver.Spec(net + suffix, ENV, make_config(net, n, max_hidden, **overrides))
        for net in nets
        for suffix, overrides in reading_variants(args, net)
    ]
    names = sorted(s.name for s in specs)
    return driver.run_profile("grid_nxcsf", args, PROFILES, specs, names, PAPER)


if __name__ == "__main__":
    main(sys.argv[1:])
