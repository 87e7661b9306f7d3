"""The golden runs (tests/golden/): today's engine reproduces them bit for bit.

Each case is a short run of one configuration (SNN, MLP, SNN-TCS, MLP-TCS on the grid world,
SNN-TCS on mountain car) written by `tests/golden/make_golden.py` before the fast step loop
(issue "Paper scale in minutes") went in, with its config written out in full. Every curve of
every seed and every leaf of the final population must come out the same, bit for bit. The
cases run compiled as users run them (XLA's optimisations on), the arithmetic they were written
with; the rest of the suite compiles with most optimisations off (tests/conftest.py).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import jax
import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
_spec = importlib.util.spec_from_file_location("make_golden", GOLDEN / "make_golden.py")
make_golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_golden)


@pytest.fixture
def optimised_xla():
    before = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", False)
    yield
    jax.config.update("jax_disable_most_optimizations", before)


# The grid's SNN and MLP cases run in the default suite; the TCS and mountain-car ones (as long
# again) in the slow tests, which CI runs too.
DEFAULT_CASES = ("grid-snn", "grid-mlp")


@pytest.mark.parametrize(
    "case",
    [
        c if c in DEFAULT_CASES else pytest.param(c, marks=pytest.mark.slow)
        for c in make_golden.CASES
    ],
)
def test_golden_run_reproduced_bit_for_bit(case, optimised_xla):
    spec = json.loads((GOLDEN / f"{case}.json").read_text())
    expected = dict(np.load(GOLDEN / f"{case}.npz"))
    run, results = make_golden.run_spec(spec)
    got = make_golden.arrays_of(run, results)
    assert got.keys() == expected.keys()
    for name, want in expected.items():
        # Bit patterns, so that -0.0 against 0.0 or a NaN's payload would show too.
        have = np.asarray(got[name])
        assert have.dtype == want.dtype and have.shape == want.shape, name
        assert have.tobytes() == want.tobytes(), f"{case}: {name} differs"


def test_golden_specs_hold_every_config_field():
    """A case's config is written out in full, so a change of defaults cannot move it."""
    import dataclasses

    from jaxlcs.config import XCSFConfig

    fields = {f.name for f in dataclasses.fields(XCSFConfig)}
    for case in make_golden.CASES:
        spec = json.loads((GOLDEN / f"{case}.json").read_text())
        assert set(spec["config"]) == fields, case
        assert spec["env_params"], case
