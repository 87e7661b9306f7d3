"""Spiking vs MLP TCS on the noisy continuous grid world (paper Sect. 8.1, Table 2).

    python -m experiments.grid_tcs --quick                    # minutes on 2 CPU cores
    python -m experiments.grid_tcs --paper                    # N = 20000, 20000 trials, 10 seeds
    python -m experiments.grid_tcs --quick --time-base both   # both readings of t_t (SPEC 8.2)
    python -m experiments.grid_tcs --quick --mutation-scale both  # both weight-step readings

TCS with phi 0.45, rho 0.005, timeout 20 and the Sect. 7 parameters otherwise. Steps-to-goal
counts [M] formations (SPEC 4.10); an optimal probe takes n* moves in ceil(n*/20) = 2 formations
(SPEC 5.2). The payoff's t_t counts [M] formations by default; `--time-base steps` counts discrete
steps, `both` runs both (configurations "<net>" and "<net>-steps"); `--mutation-scale mu` adds
"-mu" (SPEC 3.3 [A]), `--eps0 literal` "-eps0lit" (SPEC 8.1), `--membranes reset` "-memreset"
(an ablation of SPEC 2.7's persistent membranes) and `--reselection member` "-bymember" (an
ablation of SPEC 4.8: a continuing set explores by a roulette over its members rather than its
actions). `--snn-input current` "-inputcurrent" (an ablation of SPEC 2.4: the input values drive
the spiking hidden layer directly instead of through input neurons, which from fresh membranes
give one spike train for every input in [0.225, 0.701); spiking configurations only;
`experiments.common.READINGS`). `--phi` sets eq. 7's reward discount (default the paper's 0.45;
others are an ablation, kept in the configuration's settings).
Results, checkpoints and resumption as `experiments.driver`.
"""

from __future__ import annotations

import sys

from experiments import driver, grid_nxcsf
from experiments.common import (
    add_phi_option,
    add_reading_options,
    experiment_parser,
    reading_variants,
)
from jaxlcs import paper
from jaxlcs.config import XCSFConfig

ENV = "gridworld"
DEFAULT_TIME_BASE = XCSFConfig.tcs_time_base
PROFILES = grid_nxcsf.PROFILES  # [P] Sect. 8.1: "All other parameters were identical to Sect. 7"
# Paper Table 2 (means of 10 runs) and its p-values for SNN vs MLP.
PAPER = paper.TABLE2
TCS = {"phi": 0.45, "rho": 0.005, "timeout": 20}


def config_name(net: str, base: str) -> str:
    return net if base == DEFAULT_TIME_BASE else f"{net}-{base}"


def make_config(
    net: str, n: int, max_hidden: int, base: str = DEFAULT_TIME_BASE, **overrides
) -> XCSFConfig:
    return XCSFConfig(
        net=net, N=n, max_hidden=max_hidden, tcs=True, tcs_time_base=base, **{**TCS, **overrides}
    )


def main(argv: list[str] | None = None) -> dict:
    ap = experiment_parser(
        __doc__, "the quick profile", "N=20000, 20000 trials, 10 seeds", population=True
    )
    ap.add_argument("--net", choices=["snn", "mlp", "both"], default="both")
    ap.add_argument(
        "--time-base", choices=["formations", "steps", "both"], default=DEFAULT_TIME_BASE
    )
    add_reading_options(ap, tcs=True)
    add_phi_option(ap)
    args = ap.parse_args(argv)
    _, profile = driver.profile_of(args, PROFILES)
    nets = ["snn", "mlp"] if args.net == "both" else [args.net]
    bases = ["formations", "steps"] if args.time_base == "both" else [args.time_base]
    n = args.N or profile["N"]
    max_hidden = args.max_hidden or profile["max_hidden"]
    specs = [
        driver.Spec(
            config_name(net, b) + suffix,
            ENV,
            make_config(net, n, max_hidden, b, **kw),
        )
        for net in nets
        for suffix, kw in reading_variants(args, net)
        for b in bases
    ]
    names = sorted(s.name for s in specs)
    return driver.run_profile("grid_tcs", args, PROFILES, specs, names, PAPER)


if __name__ == "__main__":
    main(sys.argv[1:])
