"""experiments.analysis.blocks: a run's learning curve per block of exploit trials and probes."""

import json
import pickle

import numpy as np
import pytest

from experiments import grid_tcs
from experiments.analysis import blocks
from jaxlcs import tcs

TINY = ["--trials", "8", "--N", "60", "--seeds", "2", "--max-hidden", "4", "--no-progress"]


def test_blocks_of_hand_made_curves():
    """Ten exploit trials in blocks of 4 (the last holds 2), probes one per exploit trial, and
    population records every 4 explore + exploit trials."""
    curves = {
        "exploit_steps": np.arange(1, 11),
        "exploit_formations": np.array([1, 2, 3, 30, 5, 6, 7, 8, 12, 11]),
        "exploit_goal": np.array([1, 1, 0, 1, 1, 1, 1, 1, 1, 0], bool),
        "exploit_drop_forced": np.array([0, 1, 1, 20, 2, 3, 4, 5, 8, 6]),
        "exploit_drop_timeout": np.array([0, 0, 1, 9, 2, 2, 2, 2, 3, 4]),
        "probe_optimal": np.array([0, 1, 1, 0, 1, 1, 1, 1, 0, 1], bool),
        "probe_goal": np.array([1, 1, 1, 0, 1, 1, 1, 1, 1, 1], bool),
        "probe_opt": np.full(10, 28),
        "probe_steps": np.full(10, 30),
        "probe_formations": np.array([2, 3, 2, 2, 2, 2, 3, 3, 2, 2]),
        "stats_trial": np.array([4, 8, 12, 16, 20]),
        "mu": np.array([0.1, 0.2, 0.3, 0.4, 0.5]),
        "connected": np.array([1.0, 2, 3, 4, 5]),
        "macroclassifiers": np.array([10.0, 20, 30, 40, 50]),
    }
    rows = blocks.seed_blocks(curves, 4, within=11, timeout=20)
    assert [r["exploit_trials"] for r in rows] == [[0, 4], [4, 8], [8, 10]]
    assert [r["steps_mean"] for r in rows] == [2.5, 6.5, 9.5]
    assert [r["steps_median"] for r in rows] == [2.5, 6.5, 9.5]
    assert [r["formations_mean"] for r in rows] == [9.0, 6.5, 11.5]
    assert [r["goal_share"] for r in rows] == [0.75, 1.0, 0.5]
    assert [r["drop_forced_mean"] for r in rows] == [5.5, 3.5, 7.0]
    assert [r["drop_timeout_mean"] for r in rows] == [2.5, 2.0, 3.5]
    assert "drop_roulette_mean" not in rows[0]  # a curve the run does not have
    # Within 11 formations and at the goal: trials 0, 1 (2 is not at the goal, 3 takes 30);
    # 4-7; trial 8 takes 12, trial 9 is not at the goal.
    assert [r["goal_within"] for r in rows] == [2, 4, 0]
    assert [r["probe_optimal"] for r in rows] == [0.5, 1.0, 0.5]
    assert [r["probe_streak"] for r in rows] == [2, 4, 1]
    assert [r["probe_goal"] for r in rows] == [0.75, 1.0, 1.0]
    # The fewest formations for n* = 28 at timeout 20 is 2, at the goal: probes 0 and 2 (3 is
    # not at the goal); 4 and 5; 8 and 9.
    assert [r["probe_fewest"] for r in rows] == [0.5, 0.5, 1.0]
    assert "probe_fewest" not in blocks.seed_blocks(curves, 4)[0]
    # Exploit trial j ends at explore + exploit trial 2j + 2: blocks end at 8, 16 and 20.
    assert [r["mu"] for r in rows] == [0.2, 0.4, 0.5]
    assert [r["macroclassifiers"] for r in rows] == [20.0, 40.0, 50.0]
    # Without TCS, goal or probe curves the block has only what there is.
    bare = blocks.seed_blocks({"exploit_steps": np.arange(3)}, 2)
    assert set(bare[0]) == {"exploit_trials", "steps_mean", "steps_median", *blocks.STATE_COLUMNS}
    assert np.isnan(bare[0]["mu"])
    with pytest.raises(ValueError, match="every must be >= 1"):
        blocks.seed_blocks(curves, 0)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A tiny finished grid TCS run (2 seeds): curves, summary, final checkpoint and snapshots
    after 4 and 8 trials."""
    out = tmp_path_factory.mktemp("blocks") / "tcs"
    grid_tcs.main([*TINY, "--net", "mlp", "--out", str(out), "--snapshot-every", "4"])
    return out


@pytest.mark.slow
def test_snapshots_of_an_experiment_hold_its_first_trials(finished):
    snaps = finished / "snapshots"
    assert sorted(p.name for p in snaps.iterdir()) == ["mlp.trial4.ckpt", "mlp.trial8.ckpt"]
    whole = blocks.main([str(finished), "--every", "2"])  # snapshots are no configuration
    assert whole["source"] == str(finished / "mlp_curves.npz")
    early = blocks.main([str(snaps / "mlp.trial4.ckpt"), "--every", "2"])
    # At least 4 explore + exploit trials (the slowest seed's; the other may be a trial on):
    # the first 2 exploit trials, the whole run's first block.
    for seed in ("0", "1"):
        row = early["seeds"][seed][0]
        assert row["exploit_trials"] == [0, 2]
        assert row["steps_mean"] == whole["seeds"][seed][0]["steps_mean"]
    with pytest.raises(ValueError, match="--snapshot-every must be >= 1, got 0"):
        grid_tcs.main([*TINY, "--out", str(finished.parent / "x"), "--snapshot-every", "0"])


@pytest.mark.slow
def test_blocks_of_a_finished_tcs_run_and_of_its_checkpoint(finished, tmp_path, capsys):
    out = finished
    capsys.readouterr()
    got = blocks.main([str(out), "--every", "3", "--within", "2", "--json", str(tmp_path / "b")])
    text = capsys.readouterr().out
    assert "seed 0: 2 blocks" in text and "goal within 2 [M]" in text
    assert blocks._fmt(13050.0) == "13050" and blocks._fmt(0.12345) == "0.1235"
    with np.load(out / "mlp_curves.npz") as f:
        arrays = dict(f)
    for i, seed in enumerate((0, 1)):
        rows = got["seeds"][str(seed)]
        steps = arrays["exploit_steps"][i]
        assert steps.size == 4
        assert [r["exploit_trials"] for r in rows] == [[0, 3], [3, 4]]
        assert rows[0]["steps_mean"] == pytest.approx(steps[:3].mean())
        assert rows[1]["formations_mean"] == pytest.approx(arrays["exploit_formations"][i][3])
        assert rows[0]["probe_optimal"] == pytest.approx(arrays["probe_optimal"][i][:3].mean())
        assert rows[1]["macroclassifiers"] == arrays["macroclassifiers"][i][-1]
        least = tcs.optimal_formations(arrays["probe_opt"][i][:3], 20)
        fewest = arrays["probe_goal"][i][:3] & (arrays["probe_formations"][i][:3] == least)
        assert rows[0]["probe_fewest"] == pytest.approx(fewest.mean())
    assert json.loads((tmp_path / "b").read_text())["seeds"].keys() == {"0", "1"}
    # The final checkpoint gives the same rows as the curves.
    again = blocks.main([str(out / "mlp.final.ckpt"), "--every", "3", "--within", "2"])
    np.testing.assert_equal(again["seeds"], got["seeds"])


@pytest.mark.slow
def test_blocks_of_a_running_folder_and_refusals(finished, tmp_path):
    """A folder that holds only a running configuration's `<name>.ckpt` is read from it."""
    (tmp_path / "mlp.ckpt").write_bytes((finished / "mlp.final.ckpt").read_bytes())
    got = blocks.main([str(tmp_path), "--every", "2"])
    assert got["source"] == str(tmp_path / "mlp.ckpt")
    with np.load(finished / "mlp_curves.npz") as f:
        steps = f["exploit_steps"]
    rows = got["seeds"]["1"]
    assert [r["exploit_trials"] for r in rows] == [[0, 2], [2, 4]]
    assert [r["steps_mean"] for r in rows] == pytest.approx(
        [steps[1, :2].mean(), steps[1, 2:].mean()]
    )
    with pytest.raises(ValueError, match="does not exist"):
        blocks.main([str(tmp_path / "none.ckpt")])
    with pytest.raises(ValueError, match="does not exist"):
        blocks.main([str(tmp_path / "none")])
    with pytest.raises(ValueError, match="no configuration 'snn'; it has \\['mlp'\\]"):
        blocks.main([f"{tmp_path}:snn"])
    (tmp_path / "snn.ckpt").write_bytes((tmp_path / "mlp.ckpt").read_bytes())
    with pytest.raises(ValueError, match="holds 2 configurations"):
        blocks.main([str(tmp_path)])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="holds no curves"):
        blocks.main([str(tmp_path / "empty")])
    (tmp_path / "bad.ckpt").write_bytes(pickle.dumps({"curves": []}))
    with pytest.raises(ValueError, match="is not a jaxlcs.runner.Run checkpoint"):
        blocks.main([str(tmp_path / "bad.ckpt")])
    with pytest.raises(ValueError, match="--every must be >= 1"):
        blocks.main([f"{tmp_path}:mlp", "--every", "0"])
    with pytest.raises(ValueError, match="--within must be >= 1"):
        blocks.main([f"{tmp_path}:mlp", "--within", "0"])
