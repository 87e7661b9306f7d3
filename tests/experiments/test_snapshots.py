"""experiments.analysis.snapshots: where a TCS run's [M] formations come from, window by window."""

import dataclasses
import pickle
import shutil

import numpy as np
import pytest

from experiments.analysis import blocks, snapshots
from jaxlcs import tcs


@pytest.mark.slow
def test_windows_decompose_the_formations_of_each_exploit_trial(tcs_snapshot_run):
    got = snapshots.main([str(tcs_snapshot_run)])
    assert got["name"] == "mlp"
    assert [p.rsplit("/", 1)[1] for p in got["snapshots"]] == [
        f"mlp.trial{n}.ckpt" for n in (4, 8, 12)
    ]
    rows = got["seeds"]["0"]
    with np.load(tcs_snapshot_run / "mlp_curves.npz") as f:
        forms, steps = f["exploit_formations"][0], f["exploit_steps"][0]
    # Explore and exploit alternate: 2 exploit trials per window of 4 trials, covering the run.
    assert [r["trials"] for r in rows] == [[0, 4], [4, 8], [8, 12]]
    assert [r["exploit_trials"] for r in rows] == [[0, 2], [2, 4], [4, 6]]
    for r in rows:
        lo, hi = r["exploit_trials"]
        assert r["formations"] == pytest.approx(forms[lo:hi].mean())
        assert r["steps"] == pytest.approx(steps[lo:hi].mean())
        # The counters and the curves are recorded apart: one [M] at the start, one per drop.
        drops = sum(r[k] for k in tcs.DROPS)
        assert r["formations"] == pytest.approx(1 + drops)
        assert r["drop_forced"] == 0  # nothing forces a drop on the grid
    assert sum(r["drop_timeout"] + r["drop_none_match"] + r["drop_roulette"] for r in rows) > 0
    # The windows' counts add up to the final checkpoint's exploit counters.
    with open(tcs_snapshot_run / "mlp.final.ckpt", "rb") as f:
        final = pickle.load(f)["counters"]
    for k in snapshots.COUNTED:
        assert sum(2 * r[k] for r in rows) == pytest.approx(final[f"exploit_{k}"][0])
    with np.load(tcs_snapshot_run / "mlp_curves.npz") as f:
        final_stats = {k: f[k][0][-1] for k in blocks.STATE_COLUMNS}
    assert {k: rows[-1][k] for k in blocks.STATE_COLUMNS} == pytest.approx(final_stats)


@pytest.mark.slow
def test_refusals(tcs_snapshot_run, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        snapshots.main([str(tmp_path / "none")])
    with pytest.raises(ValueError, match="holds no snapshots"):
        snapshots.main([str(tmp_path)])
    two = tmp_path / "two"
    shutil.copytree(tcs_snapshot_run / "snapshots", two)
    shutil.copy(two / "mlp.trial4.ckpt", two / "other.trial4.ckpt")
    with pytest.raises(ValueError, match=r"snapshots of \['mlp', 'other'\]; pick one with --name"):
        snapshots.main([str(two)])
    assert len(snapshots.main([str(two), "--name", "other"])["seeds"]["0"]) == 1
    with pytest.raises(ValueError, match="no snapshots of 'snn'; it has"):
        snapshots.main([str(two), "--name", "snn"])
    plain = tmp_path / "plain"
    plain.mkdir()
    with open(two / "mlp.trial4.ckpt", "rb") as f:
        blob = pickle.load(f)
    blob["config"] = dataclasses.replace(blob["config"], tcs=False)
    (plain / "mlp.trial4.ckpt").write_bytes(pickle.dumps(blob))
    with pytest.raises(ValueError, match="run without TCS"):
        snapshots.main([str(plain)])
