"""Spiking TCS at grid steps 0.05 and 0.005 (paper Sect. 8.2, Table 3).

    python -m experiments.grid_tcs_small_step --quick
    python -m experiments.grid_tcs_small_step --paper   # N = 20000, 20000 trials, 10 seeds
    python -m experiments.grid_tcs_small_step --quick --baselines   # + 2 baselines

"step0.05" is `experiments.grid_tcs`'s spiking TCS (timeout 20); "step0.005" the same learner on the
step-0.005 world (trial cap 2000 moves, SPEC 5.3) with timeout 200, where an optimal probe is n*
moves in ceil(n*/200) formations. `--baselines` adds the paper's two negative results at 0.005:
spiking N-XCSF without TCS ("snn-xcs-step0.005") and MLP-TCS ("mlp-tcs-step0.005"); the 201x201
Q-learner is part of `python -m experiments.grid_qlearning`. `--phi` sets eq. 7's discount in every
TCS configuration (default the paper's 0.45; others are an ablation). Results as
`experiments.driver`.
"""

from __future__ import annotations

import sys

from experiments import driver, grid_tcs
from experiments.common import add_phi_option, experiment_parser
from experiments.grid_tcs import TCS
from jaxlcs import paper
from jaxlcs.config import XCSFConfig

PROFILES = grid_tcs.PROFILES  # [P] Sect. 8.2: "all other LCS parameters are identical"
PAPER = paper.TABLE3
NAMES = ("step0.05", "step0.005")
SMALL = "gridworld-small-step"


def specs(n: int, max_hidden: int, baselines: bool = False) -> list[driver.Spec]:
    def cfg(net="snn", tcs=True, timeout=TCS["timeout"]):
        tcs_args = {**TCS, "timeout": timeout} if tcs else {}
        return XCSFConfig(net=net, N=n, max_hidden=max_hidden, tcs=tcs, **tcs_args)

    out = [
        driver.Spec("step0.05", "gridworld", cfg()),
        driver.Spec("step0.005", SMALL, cfg(timeout=200)),
    ]
    if baselines:
        out += [
            driver.Spec("snn-xcs-step0.005", SMALL, cfg(tcs=False)),
            driver.Spec("mlp-tcs-step0.005", SMALL, cfg(net="mlp", timeout=200)),
        ]
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = experiment_parser(
        __doc__, "the quick profile", "N=20000, 20000 trials, 10 seeds", population=True
    )
    ap.add_argument("--baselines", action="store_true", help="also non-TCS SNN and MLP-TCS")
    add_phi_option(ap)
    args = ap.parse_args(argv)
    _, profile = driver.profile_of(args, PROFILES)
    n, max_hidden = args.N or profile["N"], args.max_hidden or profile["max_hidden"]
    sp = specs(n, max_hidden, args.baselines)
    names = [s.name for s in sp]
    return driver.run_profile("grid_tcs_small_step", args, PROFILES, sp, names, PAPER)


if __name__ == "__main__":
    main(sys.argv[1:])
