"""Fixtures the experiment tools' tests share."""

import pytest

from experiments import grid_tcs

TINY_TCS = ["--trials", "12", "--N", "60", "--seeds", "1", "--max-hidden", "4", "--no-progress"]


@pytest.fixture(scope="module")
def tcs_snapshot_run(tmp_path_factory):
    """A tiny MLP-TCS grid run (12 trials, one seed) with a snapshot every 4 trials: its folder,
    holding mlp_curves.npz, mlp.final.ckpt and snapshots/mlp.trial{4,8,12}.ckpt."""
    out = tmp_path_factory.mktemp("snap") / "tcs"
    grid_tcs.main([*TINY_TCS, "--net", "mlp", "--out", str(out), "--snapshot-every", "4"])
    return out
