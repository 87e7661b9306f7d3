"""The jaxlcs-vs-xcsf crosscheck end to end on a tiny run: files, curves, the t-test."""

import json

import numpy as np
import pytest
from scipy import stats

from experiments.analysis import crosscheck_xcsf as cx

pytest.importorskip("xcsf")

TINY = ["--N", "40", "--trials", "8", "--seeds", "2", "--block", "2", "--max-hidden", "4"]


def test_tiny_crosscheck_writes_consistent_results(tmp_path, capsys):
    out = tmp_path / "res"
    args = [*TINY, "--set", "explore_selection=uniform", "--out", str(out), "--no-progress"]
    cx.main(args)
    (folder,) = [p for p in out.iterdir() if p.name != "_xcsf"]
    assert folder.name == "N40-T8-S2-explore_selection=uniform"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["seeds"] == [0, 1] and summary["overrides"] == {"explore_selection": "uniform"}
    assert summary["jaxlcs_config"]["explore_selection"] == "uniform"
    curves = np.load(folder / "curves.npz")
    for name in cx.LEARNERS:
        steps = curves[f"{name}_exploit_steps"]
        assert steps.shape == (2, 4) and np.all((steps >= 1) & (steps <= 200))
        assert curves[f"{name}_exploit_goal"].shape == (2, 4)
        s = summary[name]
        # 4 exploit trials in blocks of 2; the final 10% is the last exploit trial
        np.testing.assert_allclose(s["final_exploit_steps"], steps[:, -1])
        np.testing.assert_allclose(s["block_mean_curve"], steps.reshape(2, 2, 2).mean(2).mean(0))
        assert s["best_block"] == min(s["block_mean_curve"])
    w = summary["welch"]
    a, b = (summary[n]["final_exploit_steps"] for n in cx.LEARNERS)
    if np.std(a) > 0 or np.std(b) > 0:
        ref = stats.ttest_ind(a, b, equal_var=False)
        assert w["t"] == pytest.approx(ref.statistic) and w["p"] == pytest.approx(ref.pvalue)
    assert (w["n_jaxlcs"], w["n_xcsf"]) == (2, 2)
    assert (folder / "curves.png").stat().st_size > 0
    assert "Welch" in capsys.readouterr().out
    # xcsf's side is cached: a jaxlcs-only rerun still shows it, unchanged
    cached = summary["xcsf"]["final_exploit_steps"]
    again = cx.main([*args, "--learner", "jaxlcs"])
    assert again["xcsf"]["final_exploit_steps"] == cached


def test_parse_set_reads_field_types_and_rejects_unknown():
    assert cx.parse_set(["ga_clock=explore", "mutation_size=0.2"]) == {
        "ga_clock": "explore",
        "mutation_size": 0.2,
    }
    with pytest.raises(ValueError, match="unknown XCSFConfig field 'nope'"):
        cx.parse_set(["nope=1"])
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        cx.parse_set(["explore_selection"])


def test_block_and_final_means():
    steps = np.arange(40, dtype=float).reshape(2, 20)
    np.testing.assert_allclose(cx.block_means(steps, 10), [[4.5, 14.5], [24.5, 34.5]])
    np.testing.assert_allclose(cx.final_steps(steps), [18.5, 38.5])
