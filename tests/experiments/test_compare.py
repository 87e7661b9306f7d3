"""experiments.analysis.compare: two finished configurations side by side, seed by seed, with
t-tests."""

import json

import numpy as np
import pytest
from scipy import stats

from experiments import driver, grid_nxcsf
from experiments.analysis import compare
from jaxlcs.runner import Run

TINY = ["--trials", "4", "--N", "60", "--max-hidden", "4", "--no-progress", "--net", "mlp"]


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    grid_nxcsf.main([*TINY, "--seeds", "2", "--out", str(root / "n60")])
    grid_nxcsf.main([*TINY, "--seeds", "2", "--N", "70", "--out", str(root / "n70")])
    return root


@pytest.mark.slow
def test_compare_reads_both_runs_and_tests_seed_by_seed(folders, tmp_path, capsys):
    out = compare.main([str(folders / "n60"), str(folders / "n70"), "--json", str(tmp_path / "c")])
    text = capsys.readouterr().out
    assert "settings that differ (A | B):" in text and "N: 60 | 70" in text
    assert out["differing_settings"] == [["N", 60, 70]]
    sides = {}
    for side, name in (("a", "n60"), ("b", "n70")):
        entry = json.loads((folders / name / "summary.json").read_text())["configs"]["mlp"]
        curves = np.load(folders / name / "mlp_curves.npz")
        opt = curves["probe_optimal"].astype(bool)
        streaks = [max(map(len, "".join("1" if v else "0" for v in r).split("0"))) for r in opt]
        sides[side] = {
            "neurons": entry["metrics"]["neurons"]["values"],
            "macroclassifiers": entry["metrics"]["macroclassifiers"]["values"],
            "optimal_probes": opt.mean(axis=1),
            "probe_goal": curves["probe_goal"].mean(axis=1),
            "longest_optimal_streak": streaks,
        }
    for col in ("neurons", "macroclassifiers", "optimal_probes", "probe_goal"):
        row = out["metrics"][col]
        np.testing.assert_allclose(row["a"]["values"], sides["a"][col], err_msg=col)
        np.testing.assert_allclose(row["b"]["values"], sides["b"][col], err_msg=col)
    assert (
        out["metrics"]["longest_optimal_streak"]["a"]["values"]
        == sides["a"]["longest_optimal_streak"]
    )
    a, b = sides["a"]["macroclassifiers"], sides["b"]["macroclassifiers"]
    assert out["metrics"]["macroclassifiers"]["p"] == pytest.approx(stats.ttest_ind(a, b).pvalue)
    assert json.loads((tmp_path / "c").read_text())["metrics"].keys() == out["metrics"].keys()


@pytest.mark.slow
def test_compare_of_a_run_with_itself_names_the_config_and_refuses_what_is_missing(
    folders, tmp_path, capsys
):
    out = compare.main([f"{folders / 'n60'}:mlp", str(folders / "n60")])
    assert "same settings" in capsys.readouterr().out and out["differing_settings"] == []
    assert out["metrics"]["neurons"]["a"] == out["metrics"]["neurons"]["b"]
    with pytest.raises(ValueError, match="no finished configuration"):
        compare.main([str(tmp_path), str(folders / "n60")])
    with pytest.raises(ValueError, match=r"no configuration 'snn'; it has \['mlp'\]"):
        compare.main([f"{folders / 'n60'}:snn", str(folders / "n70")])
    two = json.loads((folders / "n60" / "summary.json").read_text())
    two["configs"]["mlp2"] = two["configs"]["mlp"]
    (tmp_path / "two").mkdir()
    (tmp_path / "two" / "summary.json").write_text(json.dumps(two))
    with pytest.raises(ValueError, match=r"holds 2 configurations; name one .*'mlp', 'mlp2'"):
        compare.main([str(tmp_path / "two"), str(folders / "n60")])
    # Without probes (Khepera) there is no stability to compare, rather than a row of n/a.
    two["configs"]["mlp2"] = {**two["configs"]["mlp"], "probes": False}
    (tmp_path / "two" / "summary.json").write_text(json.dumps(two))
    out = compare.main([f"{tmp_path / 'two'}:mlp2", f"{tmp_path / 'two'}:mlp"])
    assert not set(driver.STABILITY_COLUMNS) & set(out["metrics"]) and "neurons" in out["metrics"]
    assert ["probes", False, True] in out["differing_settings"]


@pytest.mark.slow
def test_a_stopped_run_compares_on_its_checkpoint(folders, tmp_path, capsys):
    config = grid_nxcsf.make_config("mlp", 60, 4)
    run = Run(grid_nxcsf.ENV, config, seeds=[0, 1], n_trials=40, record_every=2)
    while run.ee_done.min() < 6:
        run.step()
    run.save(tmp_path / "mlp.ckpt")
    out = compare.main([str(tmp_path / "mlp.ckpt"), str(folders / "n60")])
    text = capsys.readouterr().out
    done = run.ee_done.tolist()
    assert f"a checkpoint at {done} of 40 explore + exploit trials" in text
    assert out["differing_settings"] == [["n_trials", 40, 4]]
    m = out["metrics"]
    for s, c in enumerate(run.curves):
        assert m["neurons"]["a"]["values"][s] == pytest.approx(c["connected"][-1])
        assert m["macroclassifiers"]["a"]["values"][s] == c["macroclassifiers"][-1]
        assert m["optimal_probes"]["a"]["values"][s] == pytest.approx(np.mean(c["probe_optimal"]))
        exploit = np.asarray(c["exploit_steps"], float)
        tail = exploit[-max(1, exploit.size // 10) :].mean()
        assert m["final_exploit_steps"]["a"]["values"][s] == pytest.approx(tail)
    with pytest.raises(ValueError, match="does not exist"):
        compare.main([str(tmp_path / "none.ckpt"), str(folders / "n60")])


def test_tcs_runs_compare_stability_by_formations_also_from_old_summaries(tmp_path):
    """A TCS summary from before the stability_formations column: the curves give it. The probe
    curves are replaced by hand-made ones (60 probes, n* 28): seed 0 takes the fewest formations
    (2) from probe 5 on, one move over n*; seed 1 always takes 3. So seed 0 is stable by
    formations at the trial probe 5 follows, 2 * 5 + 1 = 11, and seed 1 never."""
    from experiments import grid_tcs

    out = tmp_path / "tcs"
    tiny = ["--trials", "4", "--N", "60", "--seeds", "2", "--max-hidden", "4", "--no-progress"]
    grid_tcs.main([*tiny, "--net", "mlp", "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert "stability_formations" in summary["configs"]["mlp"]["metrics"]
    del summary["configs"]["mlp"]["metrics"]["stability_formations"]
    (out / "summary.json").write_text(json.dumps(summary))
    path = out / "mlp_curves.npz"
    with np.load(path) as f:
        arrays = dict(f)
    k = 60
    arrays["probe_opt"] = np.full((2, k), 28)
    arrays["probe_steps"] = np.full((2, k), 29)
    arrays["probe_goal"] = np.ones((2, k), bool)
    arrays["probe_optimal"] = np.zeros((2, k), bool)
    arrays["probe_formations"] = np.array([[3] * 5 + [2] * 55, [3] * k])
    np.savez(path, **arrays)
    rows = compare.main([f"{out}:mlp", f"{out}:mlp"])["metrics"]
    assert rows["stability_formations"]["a"]["values"] == [11, None]
    assert rows["stability"]["a"]["values"] == [None, None]
