"""experiments.merge: seeds run in separate folders join into what one batched run gives."""

import json
import shutil

import numpy as np
import pytest

from experiments import grid_nxcsf, merge
from jaxlcs import plots

TINY = ["--trials", "4", "--N", "60", "--max-hidden", "4", "--no-progress", "--net", "mlp"]


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("merge")
    grid_nxcsf.main([*TINY, "--seeds", "2", "--out", str(root / "both")])
    for s in (0, 1):
        grid_nxcsf.main(
            [*TINY, "--seeds", "1", "--first-seed", str(s), "--out", str(root / f"s{s}")]
        )
    return root


@pytest.mark.slow
def test_merged_seeds_equal_one_batched_run(folders, capsys):
    out = folders / "merged"
    capsys.readouterr()
    merge.main([str(folders / "s1"), str(folders / "s0"), "--out", str(out)])  # any order
    text = capsys.readouterr().out
    assert "mlp (ours)" in text and "macroclassifiers" in text
    both = json.loads((folders / "both" / "summary.json").read_text())["configs"]["mlp"]
    merged = json.loads((out / "summary.json").read_text())["configs"]["mlp"]
    assert [p["seeds"] for p in merged["parts"]] == [[0], [1]]
    parts = [json.loads((folders / f"s{s}" / "summary.json").read_text()) for s in (0, 1)]
    wall = sum(p["configs"]["mlp"]["wall_time_s"] for p in parts)
    assert merged["wall_time_s"] == pytest.approx(wall)
    for key in ("seeds", "counters", "stabilised", "metrics", "config", "env_params", "n_trials"):
        assert merged[key] == both[key], key
    b, m = np.load(folders / "both" / "mlp_curves.npz"), np.load(out / "mlp_curves.npz")
    assert set(b.files) == set(m.files)
    for k in b.files:
        np.testing.assert_array_equal(m[k], b[k], err_msg=k)
    # The notebooks' population lookup finds the first part's final checkpoint.
    insp = plots.find_population(plots.load_experiment(out), "mlp")
    assert insp is not None and "s0/mlp.final.ckpt (seed 0)" in insp.source


@pytest.mark.slow
def test_merge_refuses_what_does_not_join(folders, tmp_path):
    s0, s1 = str(folders / "s0"), str(folders / "s1")
    with pytest.raises(ValueError, match="seed 0 is in both"):
        merge.merge([folders / "s0", folders / "both"], tmp_path / "a")
    with pytest.raises(ValueError, match="at least two"):
        merge.main([s0, "--out", str(tmp_path / "b")])
    with pytest.raises(ValueError, match="out: .* is one of the folders"):
        merge.main([s0, s1, "--out", s1])
    with pytest.raises(ValueError, match="no summary.json"):
        merge.main([s0, str(tmp_path), "--out", str(tmp_path / "c")])
    # Seed 1's folder as if run at N = 70: only its summary's settings differ.
    other = tmp_path / "n70"
    shutil.copytree(s1, other)
    summary = json.loads((other / "summary.json").read_text())
    summary["configs"]["mlp"]["config"]["N"] = 70
    (other / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ValueError, match=r"other settings .*config\.N"):
        merge.main([s0, str(other), "--out", str(tmp_path / "d")])


@pytest.mark.slow
def test_a_curve_one_folder_lacks_is_left_out_and_said(folders, tmp_path, capsys):
    """A folder run before a curve existed (e.g. the TCS drop curves) still merges."""
    old = tmp_path / "old"
    shutil.copytree(folders / "s1", old)
    with np.load(old / "mlp_curves.npz") as f:
        arrays = {k: f[k] for k in f.files if k != "explore_goal"}
    np.savez(old / "mlp_curves.npz", **arrays)
    out = tmp_path / "m"
    capsys.readouterr()
    merge.main([str(folders / "s0"), str(old), "--out", str(out)])
    assert "leaving out curves not in every folder: explore_goal" in capsys.readouterr().out
    b, m = np.load(folders / "both" / "mlp_curves.npz"), np.load(out / "mlp_curves.npz")
    assert set(m.files) == set(b.files) - {"explore_goal"}
    for k in m.files:
        np.testing.assert_array_equal(m[k], b[k], err_msg=k)
