"""experiments.analysis.branch: a run continued from its snapshot under changed settings."""

import json

import numpy as np
import pytest

from experiments.analysis import branch
from jaxlcs.runner import Run


def curves(path):
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.slow
def test_a_branch_without_a_real_change_is_the_run_and_resumes(tcs_snapshot_run, tmp_path):
    snap = tcs_snapshot_run / "snapshots" / "mlp.trial4.ckpt"
    same = Run.load(snap).config.timeout  # a "change" to the value it has: the control
    out = tmp_path / "same"
    record = branch.main(
        [str(snap), "--set", f"timeout={same}", "--out", str(out), "--no-progress"]
    )
    assert record["branched_at_trial"] == 4 and record["changes"] == {"timeout": same}
    got, want = curves(out / "mlp_curves.npz"), curves(tcs_snapshot_run / "mlp_curves.npz")
    assert got.keys() == want.keys()
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    assert json.loads((out / "branch.json").read_text())["source"] == str(snap)
    # Run again, it resumes its own finished checkpoint (no step taken); another branch into
    # the same folder is refused.
    steps = Run.load(out / "mlp.ckpt").steps_taken
    again = branch.main([str(snap), "--set", f"timeout={same}", "--out", str(out)])
    assert again["branched_at_trial"] == 4
    assert Run.load(out / "mlp.ckpt").steps_taken == steps > 0
    with pytest.raises(ValueError, match="holds another branch"):
        branch.main([str(snap), "--set", "theta_ga=inf", "--out", str(out)])


@pytest.mark.slow
def test_no_ga_from_the_branch_point_keeps_the_networks(tcs_snapshot_run, tmp_path):
    snap = tcs_snapshot_run / "snapshots" / "mlp.trial4.ckpt"
    out = tmp_path / "noga"
    argv = ["--set", "theta_ga=inf", "--out", str(out), "--no-progress", "--snapshot-every", "4"]
    branch.main([str(snap), *argv])
    assert sorted(p.name for p in (out / "snapshots").iterdir()) == [
        "mlp.trial12.ckpt",
        "mlp.trial8.ckpt",
    ]
    at, noga = Run.load(snap), Run.load(out / "mlp.ckpt")
    uninterrupted = Run.load(tcs_snapshot_run / "mlp.final.ckpt")
    assert noga.config.theta_ga == float("inf") and noga.ee_done[0] == 12
    # The run itself went on with its GA; the branch ran none after trial 4.
    assert uninterrupted.results()["seeds"][0]["ga_events"] > at.results()["seeds"][0]["ga_events"]
    assert noga.results()["seeds"][0]["ga_events"] == at.results()["seeds"][0]["ga_events"]
    # The trials before the branch point are the source's, those after are new.
    got, want = curves(out / "mlp_curves.npz"), curves(tcs_snapshot_run / "mlp_curves.npz")
    np.testing.assert_array_equal(got["exploit_steps"][:, :2], want["exploit_steps"][:, :2])


@pytest.mark.parametrize(
    "text, message",
    [
        ("theta_ga", "FIELD=VALUE"),
        ("=3", "FIELD=VALUE"),
        ("N=100", "only tcs_membranes, tcs_reselection, timeout, theta_ga, phi, mu_max"),
        ("phi=fast", "'fast' is not a number"),
        ("phi=nan", "'nan' is not a number"),
        ("timeout=2.5", "'2.5' is not an integer"),
    ],
)
def test_bad_changes_are_refused_naming_the_field(text, message):
    with pytest.raises(ValueError, match=message):
        branch.parse_change(text)


@pytest.mark.slow
def test_out_of_range_values_and_missing_sources_are_refused(tcs_snapshot_run, tmp_path):
    snap = tcs_snapshot_run / "snapshots" / "mlp.trial4.ckpt"
    with pytest.raises(ValueError, match="phi must be"):
        branch.main([str(snap), "--set", "phi=-1", "--out", str(tmp_path / "a")])
    with pytest.raises(ValueError, match="does not exist"):
        branch.main([str(tmp_path / "none.ckpt"), "--set", "phi=0", "--out", str(tmp_path)])
    with pytest.raises(ValueError, match="--snapshot-every must be >= 1"):
        branch.main([str(snap), "--set", "phi=0", "--out", str(tmp_path), "--snapshot-every", "0"])
    with pytest.raises(ValueError, match="at least one --set"):
        branch.main([str(snap), "--out", str(tmp_path / "b")])
    assert branch.config_name(snap) == "mlp"
    assert branch.config_name(tcs_snapshot_run / "mlp.final.ckpt") == "mlp"
