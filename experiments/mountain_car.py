"""Spiking TCS on mountain car (paper Sect. 8.3).

    python -m experiments.mountain_car --quick
    python -m experiments.mountain_car --paper   # N = 1000, 5000 trials, 10 seeds

phi 0.45, rho 0.005, timeout 200; inputs scaled to [0, 1]; actions decoded as (H,H) forward,
(L,L) backward, mixed no push (SPEC 2.6, 5.4). There is no probe start here, so no time to
stability: the curves record discrete steps and [M] formations of every exploit trial (the
paper: one [M] per trial from any start within about 100 trials). Results as `experiments.driver`.
"""

from __future__ import annotations

import sys

from experiments import driver
from experiments.common import experiment_parser
from jaxlcs.config import XCSFConfig

ENV = "mountain-car"
PROFILES = {
    "quick": {"N": 300, "trials": 400, "seeds": 2, "max_hidden": 6, "probes": False},
    "paper": {"N": 1000, "trials": 5000, "seeds": 10, "max_hidden": 16, "probes": False},
}
# Sect. 8.3 reports curves, not a table; final structure as read off its figure.
PAPER = {"neurons": {"snn": 1.65}, "connectivity": {"snn": 84.5}}
TCS = {"phi": 0.45, "rho": 0.005, "timeout": 200}


def make_config(n: int, max_hidden: int, net: str = "snn") -> XCSFConfig:
    return XCSFConfig(net=net, N=n, max_hidden=max_hidden, tcs=True, **TCS)


def main(argv: list[str] | None = None) -> dict:
    ap = experiment_parser(
        __doc__, "the quick profile", "N=1000, 5000 trials, 10 seeds", population=True
    )
    ap.add_argument("--net", choices=["snn", "mlp", "both"], default="snn")
    args = ap.parse_args(argv)
    _, profile = driver.profile_of(args, PROFILES)
    nets = ["snn", "mlp"] if args.net == "both" else [args.net]
    n, h = args.N or profile["N"], args.max_hidden or profile["max_hidden"]
    specs = [driver.Spec(net, ENV, make_config(n, h, net)) for net in nets]
    return driver.run_profile("mountain_car", args, PROFILES, specs, nets, PAPER)


if __name__ == "__main__":
    main(sys.argv[1:])
