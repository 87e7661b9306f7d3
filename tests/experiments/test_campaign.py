"""experiments.campaign and `reproduce --from-results`: seed records of tiny real runs (under the
test folder the overrides send them to), what each column runs, a paper seed's record size,
bad input, the tables rebuilt from records (checked against numbers computed here from the raw
npz arrays), the README block, and (slow) Ray tasks giving the records of one process."""

import json
import os
import shutil
import zipfile

import numpy as np
import pytest
from scipy import stats

from envs import GridParams
from experiments import (
    campaign,
    driver,
    grid_nxcsf,
    grid_qlearning,
    grid_tcs,
    grid_tcs_small_step,
    khepera,
    mountain_car,
    paper_report,
    reproduce,
)
from jaxlcs import XCSFConfig, tcs
from jaxlcs.results import Results
from jaxlcs.runner import STAT_NAMES, Run

TINY = ["--trials", "8", "--N", "60", "--max-hidden", "4", "--no-progress"]


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    """Two seeds of table1/mlp and of qlearning/step0.05 at test overrides; the test folder."""
    root = tmp_path_factory.mktemp("campaign")
    argv = ["table1/mlp", "qlearning/step0.05", "--seeds", "2", "--out", str(root / "paper")]
    written = campaign.main([*argv, *TINY])
    assert len(written) == 4
    return root / "paper-test"


def _npz(path):
    """A record read with numpy and json alone."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return json.loads(arrays.pop("meta.json").tobytes()), arrays


@pytest.mark.slow
def test_each_seed_gets_its_record_in_the_test_folder(records):
    assert not (records.parent / "paper").exists()  # overrides never write beside the paper's
    for table, column in (("table1", "mlp"), ("qlearning", "step0.05")):
        folder = records / table / column
        assert sorted(p.name for p in folder.iterdir()) == ["seed0.npz", "seed1.npz"]  # no ckpt
        for seed in (0, 1):
            meta, arrays = _npz(folder / f"seed{seed}.npz")
            extra = meta["extra"]
            assert (extra["table"], extra["column"], extra["profile"]) == (table, column, "test")
            assert extra["batch"] == [seed] and extra["machine"]["cores"] == os.cpu_count()
            assert extra["command"].startswith("python -m experiments.campaign table1/mlp q")
            assert meta["n_trials"] == 8 and arrays["seeds"].tolist() == [seed]
            assert arrays["curve/exploit_steps"].shape == (1, 4)  # 8 trials: 4 exploit
    meta, _ = _npz(records / "table1" / "mlp" / "seed0.npz")
    assert (meta["config"]["N"], meta["config"]["max_hidden"], meta["config"]["net"]) == (
        60,
        4,
        "mlp",
    )


@pytest.mark.slow
def test_a_record_is_the_seeds_own_run_and_gives_its_table_columns(records):
    """Seed 1 of the campaign equals a Run of seed 1 alone at the same settings, and the Table
    columns from the record equal those `driver` computes from that Run's own results."""
    cfg = grid_nxcsf.make_config("mlp", 60, 4)
    run = Run(grid_nxcsf.ENV, cfg, [1], 8)
    run.run(progress=False)
    direct = run.results()
    rec = campaign.load_record(records / "table1" / "mlp" / "seed1.npz")
    for name, curve in direct["seeds"][0]["curves"].items():
        np.testing.assert_array_equal(rec.curves[name][0], curve, err_msg=name)
    assert driver.summarise_config(rec)["metrics"] == driver.summarise_config(direct)["metrics"]


@pytest.mark.slow
def test_a_rerun_skips_finished_seeds_and_runs_only_the_new_ones(records, tmp_path, capsys):
    out = tmp_path / "paper-test"
    shutil.copytree(records, out)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*.npz")}
    argv = ["table1/mlp", "--out", str(tmp_path / "paper"), *TINY]
    assert campaign.main([*argv, "qlearning/step0.05", "--seeds", "2"]) == []
    printed = capsys.readouterr().out
    assert "table1/mlp: 2 of 2 seeds finished earlier, 0 to run" in printed
    assert "qlearning/step0.05: 2 of 2 seeds finished earlier, 0 to run" in printed
    assert campaign.main([*argv, "--seeds", "3"]) == [out / "table1" / "mlp" / "seed2.npz"]
    assert {p: p.stat().st_mtime_ns for p in before} == before


@pytest.mark.slow
def test_bad_targets_and_records_are_refused_by_name(records, tmp_path):
    with pytest.raises(ValueError, match=r"unknown table 'table9'.*table1/snn, table1/mlp"):
        campaign.main(["table9", *TINY])
    with pytest.raises(ValueError, match=r"unknown column 'cnn' of table2; its columns: snn, mlp"):
        campaign.main(["table2/cnn", *TINY])
    with pytest.raises(ValueError, match="name at least one"):
        campaign.main([])
    out = tmp_path / "paper-test"
    shutil.copytree(records, out)
    argv = ["table1/mlp", "--seeds", "2", "--out", str(tmp_path / "paper")]
    # Other settings: N = 61 finds the N = 60 records and stops before running anything.
    with pytest.raises(ValueError, match=r"seed0\.npz was run with other settings.*config\.N"):
        campaign.main([*argv, "--trials", "8", "--N", "61", "--max-hidden", "4"])
    (out / "table1" / "mlp" / "seed1.npz").write_bytes(b"not an npz")
    with pytest.raises(ValueError, match=r"seed1\.npz is corrupt or not a record"):
        campaign.main([*argv, *TINY])


def _captured_specs(monkeypatch, main, argv):
    """The specs a script's main hands `driver.run_profile` (which runs nothing here)."""
    seen = []

    def capture(experiment, args, profiles, specs, names, paper):
        seen.append((specs, profiles["paper"]))
        raise KeyboardInterrupt  # stop the script here

    monkeypatch.setattr(driver, "run_profile", capture)
    with pytest.raises(KeyboardInterrupt):
        main(argv)
    return seen[0]


@pytest.mark.parametrize(
    "table, main",
    [
        ("table1", grid_nxcsf.main),
        ("table2", grid_tcs.main),
        ("table3", grid_tcs_small_step.main),
        ("mountain_car", mountain_car.main),
        ("khepera", khepera.main),
    ],
)
def test_each_column_runs_what_its_script_runs_with_paper(monkeypatch, table, main):
    args = ["--paper", "--baselines"] if table == "table3" else ["--paper", "--net", "both"]
    if table == "khepera":
        args = ["--paper"]
    specs, profile = _captured_specs(monkeypatch, main, args)
    by_name = {s.name: s for s in specs}
    for column in campaign.TABLES[table].columns:
        s = campaign.setting(table, column)
        spec = by_name[column]
        assert (s.env, s.config, s.env_params) == (spec.env, spec.config, spec.env_params)
        assert (s.n_trials, s.probes) == (profile["trials"], profile.get("probes", True))
    assert campaign.setting(table, campaign.TABLES[table].columns[0], trials=8).n_trials == 8


def test_qlearning_columns_run_what_the_script_runs_with_paper(monkeypatch, tmp_path):
    seen = {}

    def capture(seeds, env, params, cfg, n_trials, *rest):
        seen[float(params.step)] = (params, cfg, n_trials, list(seeds))
        raise KeyboardInterrupt

    monkeypatch.setattr(grid_qlearning.qlearning, "run", capture)
    for grid in ("0.05", "0.005"):
        with pytest.raises(KeyboardInterrupt):
            argv = ["--paper", "--grid", grid, "--out", str(tmp_path), "--no-progress"]
            grid_qlearning.main(argv)
    for column, step in (("step0.05", 0.05), ("step0.005", 0.005)):
        s = campaign.setting("qlearning", column)
        params, cfg, n_trials, seeds = seen[step]
        assert (s.env_params, s.config, s.n_trials) == (params, cfg, n_trials)
        assert seeds == list(range(10))


def test_table3_step005_is_table2_snn():
    assert campaign.resolve("table3", "step0.05") == ("table2", "snn")
    assert campaign.resolve("table3", "step0.005") == ("table3", "step0.005")
    cols = campaign.columns_for(["table2/snn", "table3/step0.05"], campaign.DEFAULT_OUT)
    assert [c.name for c in cols] == ["table2/snn"]


@pytest.mark.slow
def test_a_paper_seed_record_is_well_under_2_mb(records, tmp_path):
    """A TCS grid record at the paper's 20000 trials (the most curves and the longest ones):
    10000 explore, exploit and probe trials each, 401 recordings of the population statistics
    (every 50 trials and after the last), filled with random values over each curve's range
    (random values compress worse than a run's). Its uncompressed size bounds it as well."""
    rng = np.random.default_rng(0)
    real = campaign.load_record(records / "table1" / "mlp" / "seed0.npz")
    extra_tcs = [
        f"{k}_{r}" for k in ("explore", "exploit", "probe") for r in ("formations", *tcs.DROPS)
    ]
    per_trial, n_stats = 10000, 20000 // 50 + 1
    curves = {}
    for name in [*real.curves, *extra_tcs]:
        if name in STAT_NAMES:
            curves[name] = rng.uniform(0, 100, (1, n_stats))
        elif name == "stats_trial":
            curves[name] = np.arange(0, 20001, 50)[None]
        elif name.endswith(("_goal", "_optimal")):
            curves[name] = rng.random((1, per_trial)) < 0.5
        else:  # steps up to the 0.005 grid's 2000-move cap; formations and drops
            curves[name] = rng.integers(0, 2001, (1, per_trial))
    assert len(curves) == len(real.curves) + 15  # TCS adds formations and 4 drops per kind
    big = Results(real.meta, real.seeds, curves, real.scalars)
    path = big.save(tmp_path / "paper-seed.npz", population=False)
    uncompressed = sum(a.nbytes for a in curves.values())
    print(f"paper seed record: {path.stat().st_size} bytes, {uncompressed} uncompressed")
    assert path.stat().st_size < 1_000_000 and uncompressed < 2_000_000


# ------------------------------------------------------------------------- the tables


FAKE_SNN = {  # chosen numbers for three FAKE table1/snn records (see `fake_root`)
    "final_mu": [0.3, 0.32, 0.35],
    "final_connected": [4.0, 5.5, 4.5],
    "final_connectivity": [70.0, 75.0, 71.0],
    "final_macroclassifiers": [3000.0, 2900.0, 3300.0],
    "time_to_stability": [8001, 9003, -1],
    "stabilised": [True, True, False],
}


@pytest.fixture
def fake_root(records, tmp_path):
    """The real tiny table1/mlp and qlearning records, plus FAKE records: table1/snn seeds 0-2
    are copies of the real mlp seed 0's record with `FAKE_SNN`'s numbers and net "snn" written
    in, and table2/snn seed 0 a copy relabelled as table2/snn (for table3/step0.05 to read)."""
    root = tmp_path / "paper-test"
    shutil.copytree(records, root)
    real = Results.load(records / "table1" / "mlp" / "seed0.npz")
    for k in range(3):
        fake = real.select([0])
        fake.seeds = np.array([k])
        fake.meta = json.loads(json.dumps(real.meta))
        fake.meta["config"]["net"] = "snn"
        fake.meta["extra"].update(column="snn", batch=[k])
        for name, values in FAKE_SNN.items():
            fake.scalars[name] = np.asarray(values[k : k + 1])
        fake.save(root / "table1" / "snn" / f"seed{k}.npz")
    twin = real.select([0])
    twin.meta = json.loads(json.dumps(real.meta))
    twin.meta["extra"].update(table="table2", column="snn")
    twin.save(root / "table2" / "snn" / "seed0.npz")
    return root


def _expected(root):
    """Per column and Table metric, the per-seed values from the raw npz arrays."""
    out = {}
    for col in ("mlp", "snn"):
        files = sorted((root / "table1" / col).glob("seed*.npz"))
        arrays = [_npz(f)[1] for f in files]
        out[col] = {
            m: np.array([a[f"scalar/final_{s}"][0] for a in arrays])
            for m, s in (
                ("mutation", "mu"),
                ("neurons", "connected"),
                ("connectivity", "connectivity"),
                ("macroclassifiers", "macroclassifiers"),
            )
        }
        out[col]["final_exploit_steps"] = np.array(
            [a["curve/exploit_steps"][0, -1:].mean() for a in arrays]  # 10% of 8 trials: 1
        )
    return out


def _text(values) -> str:
    v = np.asarray(values, float)
    return f"{v.mean():.4g} ± {v.std(ddof=1):.3g} (n={v.size})"


@pytest.mark.slow
def test_tables_from_records_match_numbers_computed_from_the_arrays(fake_root, tmp_path):
    out, readme = tmp_path / "report", tmp_path / "README.md"
    readme.write_text("intro\n<!-- results:begin -->\nold table\n<!-- results:end -->\nafter\n")
    argv = ["--from-results", str(fake_root), "--out", str(out), "--readme", str(readme)]
    assert reproduce.main(argv) == []
    text = (out / "REPORT.md").read_text()
    want = _expected(fake_root)
    reports = {r.table.name: r for r in paper_report.build(fake_root)}
    rows = {r.metric: r for r in reports["table1"].rows}
    for metric in ("mutation", "neurons", "connectivity", "macroclassifiers"):
        snn, mlp = want["snn"][metric], want["mlp"][metric]
        np.testing.assert_allclose(snn, FAKE_SNN[f"final_{driver.METRIC_SOURCE[metric]}"])
        p = stats.ttest_ind(snn, mlp, equal_var=True).pvalue
        assert rows[metric].ours["snn"]["mean"] == pytest.approx(snn.mean())
        assert rows[metric].ours["mlp"]["std"] == pytest.approx(mlp.std(ddof=1))
        assert rows[metric].p_ours == pytest.approx(p)
        line = f"| {metric} | {_text(snn)} | "
        assert line in text and f"| {_text(mlp)} | " in text and f"| {p:.3g} |" in text
    steps = want["mlp"]["final_exploit_steps"]
    assert f"| final_exploit_steps | {_text(want['snn']['final_exploit_steps'])} |" in text
    assert f"| {_text(steps)} |" in text
    # stability: over the stabilised seeds, saying how many; none of the mlp's 8-trial seeds
    stable = np.array([8001, 9003], float)
    assert f"| stability | {_text(stable).replace('(n=2)', '(2/3 stabilised)')} | 8280.5 |" in text
    assert "| none of 2 stabilised | 11453.5 | n/a | 0.13 |" in text
    assert "| seeds | 3 | 10 | 2 | 10 |" in text
    assert (
        "- stability, mlp (paper 11453.5): **not reproduced**: none of 2 seeds stabilised" in text
    )
    # the paper's 0.108 lies outside our snn interval: said so, with the interval
    mu = want["snn"]["mutation"]
    half = stats.t.ppf(0.975, 2) * mu.std(ddof=1) / np.sqrt(3)
    assert (
        f"- mutation, snn (paper 0.108): **not reproduced**: ours {_text(mu)}, 95% CI "
        f"[{mu.mean() - half:.4g}, {mu.mean() + half:.4g}]"
    ) in text
    # Table 2 has one (FAKE) snn seed and no mlp; Table 3's step0.05 reads table2/snn's seed
    t3 = reports["table3"].columns
    assert (t3["step0.05"].n_seeds, t3["step0.05"].source, t3["step0.005"].n_seeds) == (
        1,
        "table2/snn",
        0,
    )
    assert "| seeds | 1 | 10 | 0 | 10 | 0 | 10 | 0 | 10 |  |  |" in text
    assert "**Not the paper's settings**" in text and "n_trials (8, not 20000)" in text
    # Q-learning: the final exploit steps over the last 10% of exploit trials (1 of 4)
    q = [
        _npz(f)[1]["curve/exploit_steps"][0, -1:].mean()
        for f in sorted((fake_root / "qlearning" / "step0.05").glob("*.npz"))
    ]
    assert f"| final_exploit_steps | {_text(q)} | optimal (opt 18.6) | not run |" in text
    for name in ("table1-snn", "table1-mlp", "table3-step0.05", "qlearning-step0.05"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 0
        assert f"](figures/{name}.png)" in text
    assert not (out / "figures" / "table2-mlp.png").exists()
    # README: only the block between the markers changes
    new = readme.read_text()
    assert new.startswith("intro\n<!-- results:begin -->\n") and new.endswith(
        "<!-- results:end -->\nafter\n"
    )
    assert "old table" not in new
    assert (
        f"| Table 1 | snn | 3 | {stable.mean():.4g} (2 stable) / 8280.5 | {mu.mean():.4g} / 0.108 |"
        in new
    )
    assert "| Table 2 | mlp | 0 | not run / 5687.5 |" in new


@pytest.mark.slow
def test_bad_records_and_readmes_are_refused_by_name(fake_root, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("no markers here\n")
    with pytest.raises(ValueError, match="has no <!-- results:begin -->"):
        paper_report.write(fake_root, tmp_path / "r", readme)
    with pytest.raises(ValueError, match="does not exist"):
        paper_report.build(tmp_path / "nothing")
    misplaced = fake_root / "table2" / "mlp"
    misplaced.mkdir()
    shutil.copy(fake_root / "table1" / "mlp" / "seed0.npz", misplaced / "seed0.npz")
    with pytest.raises(ValueError, match=r"is of table 'table1', not 'table2': it is in the wrong"):
        paper_report.build(fake_root)
    shutil.rmtree(misplaced)
    with zipfile.ZipFile(fake_root / "table1" / "snn" / "seed1.npz", "w") as z:
        z.writestr("seeds.npy", b"truncated")
    with pytest.raises(ValueError, match=r"snn/seed1\.npz is corrupt or not a record"):
        reproduce.main(["--from-results", str(fake_root), "--out", str(tmp_path / "r")])


def test_reproduce_from_results_takes_no_run_options(tmp_path):
    with pytest.raises(SystemExit):
        reproduce.main(["--from-results", str(tmp_path), "--quick"])
    with pytest.raises(SystemExit):
        reproduce.main(["--readme", "README.md", "--out", str(tmp_path)])


@pytest.mark.slow
def test_seeds_run_as_ray_tasks_give_the_records_of_one_process(tmp_path):
    """Two seeds as two Ray tasks on a local 2-CPU cluster write exactly the records (every curve
    and scalar array) of the same seeds run one after the other in this process."""
    ray = pytest.importorskip("ray")
    s = campaign.Setting(
        "gridworld",
        XCSFConfig(net="mlp", N=60, max_hidden=4, cover_batch=64),
        8,
        GridParams(max_steps=40),
    )
    here = campaign.Column("test", "mlp", s, tmp_path / "here")
    campaign.run_batches(campaign.plan([here], [0, 1]), progress=False)
    ray.init(num_cpus=2)
    try:
        tasks = campaign.Column("test", "mlp", s, tmp_path / "ray")
        written = campaign.run_batches(campaign.plan([tasks], [0, 1]), use_ray=True, progress=False)
    finally:
        ray.shutdown()
    assert sorted(p.name for p in written) == ["seed0.npz", "seed1.npz"]
    for seed in (0, 1):
        a = campaign.load_record(here.folder / f"seed{seed}.npz")
        b = campaign.load_record(tasks.folder / f"seed{seed}.npz")
        assert a.curves.keys() == b.curves.keys() and a.scalars.keys() == b.scalars.keys()
        for name in a.curves:
            np.testing.assert_array_equal(b.curves[name], a.curves[name], err_msg=name)
        for name in a.scalars:
            np.testing.assert_array_equal(b.scalars[name], a.scalars[name], err_msg=name)
        assert b.meta["extra"]["batch"] == [seed]
