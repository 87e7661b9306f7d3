"""jaxlcs: neural learning classifier systems (spiking and MLP N-XCSF, TCS) in JAX.

    import jaxlcs
    results = jaxlcs.train("gridworld", config=jaxlcs.XCSFConfig(net="mlp", N=500), seeds=4)
    results.curves["exploit_steps"]  # [4, trials // 2]

`train` takes a registered env name, an `envs.base.Environment` or a gymnax env; `Results` holds
every curve as an [S, T] array and saves to / loads from one .npz (`Results.save`/`load`).
"""

from jaxlcs.api import train
from jaxlcs.config import XCSFConfig
from jaxlcs.results import Results
from jaxlcs.runner import Run

__all__ = ["Results", "Run", "XCSFConfig", "train"]
