"""The Table 1 script end to end on a tiny profile: files, table, skip-on-rerun, resume."""

import dataclasses
import importlib.metadata
import json

import numpy as np
import pytest

from envs.gridworld import GridParams
from experiments import driver, grid_nxcsf
from jaxlcs.config import XCSFConfig

TINY = ["--trials", "4", "--N", "60", "--seeds", "2", "--max-hidden", "4", "--no-progress"]


def test_tiny_run_writes_summary_and_curves_then_skips(tmp_path, capsys):
    out = tmp_path / "res"
    grid_nxcsf.main([*TINY, "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["configs"]) == {"snn", "mlp"}
    for net in ("snn", "mlp"):
        entry = summary["configs"][net]
        assert entry["seeds"] == [0, 1]
        for col in ("stability", "mutation", "neurons", "connectivity", "macroclassifiers"):
            m = entry["metrics"][col]
            assert len(m["values"]) == 2 and m["n_seeds"] == 2
        curves = np.load(out / f"{net}_curves.npz")
        assert curves["exploit_steps"].shape == (2, 2)
        assert curves["probe_steps"].shape == (2, 2)
        assert not (out / f"{net}.ckpt").exists()
    text = capsys.readouterr().out
    assert "stability" in text and "macroclassifiers" in text
    # The machine and the library versions the figures came from.
    versions = summary["machine"]["versions"]
    assert versions["mujoco"] == importlib.metadata.version("mujoco")
    assert versions["jaxlib"] == importlib.metadata.version("jaxlib")
    grid_nxcsf.main([*TINY, "--out", str(out)])
    assert "finished earlier, skipping" in capsys.readouterr().out


def test_interrupted_run_resumes_from_checkpoint(tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    config = grid_nxcsf.make_config("mlp", 60, 4)
    run = grid_nxcsf.Run(grid_nxcsf.ENV, config, seeds=[0, 1], n_trials=4)
    while run.trials_done.min() < 2:
        run.step()
    run.save(out / "mlp.ckpt")
    grid_nxcsf.main([*TINY, "--net", "mlp", "--out", str(out)])
    assert "resuming" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["configs"]["mlp"]["seeds"] == [0, 1]


def test_mutation_scale_both_runs_each_reading_under_its_own_name(tmp_path, capsys):
    """--mutation-scale both: '<net>' keeps the default U(-0.1, 0.1) step, '<net>-mu' N(0, mu)."""
    out = tmp_path / "res"
    grid_nxcsf.main([*TINY, "--net", "mlp", "--mutation-scale", "both", "--out", str(out)])
    configs = json.loads((out / "summary.json").read_text())["configs"]
    assert set(configs) == {"mlp", "mlp-mu"}
    fixed, scaled = configs["mlp"]["config"], configs["mlp-mu"]["config"]
    assert (fixed["mutation_scale"], fixed["mutation_distribution"]) == ("fixed", "uniform")
    assert (scaled["mutation_scale"], scaled["mutation_distribution"]) == ("mu", "normal")
    assert {k: v for k, v in fixed.items() if not k.startswith("mutation_")} == {
        k: v for k, v in scaled.items() if not k.startswith("mutation_")
    }
    assert "mlp-mu (ours)" in capsys.readouterr().out


@pytest.mark.slow
def test_finished_result_for_other_settings_is_rerun_not_reused(tmp_path, capsys):
    out = tmp_path / "res"
    args = [*TINY, "--net", "mlp", "--out", str(out)]
    grid_nxcsf.main(args)
    capsys.readouterr()
    grid_nxcsf.main([*args, "--N", "70"])  # argparse keeps the last --N
    text = capsys.readouterr().out
    assert "for other settings; rerunning" in text and "skipping" not in text
    assert json.loads((out / "summary.json").read_text())["configs"]["mlp"]["config"]["N"] == 70


@pytest.mark.slow
def test_the_lif_kernel_choice_is_not_a_setting(tmp_path, capsys):
    # snn_kernel and its threads change how the rollout is computed, not its results: a result
    # and a checkpoint are reused across them, while a real setting still counts.
    out = tmp_path / "res"
    config = grid_nxcsf.make_config("snn", 60, 4)

    def run(cfg, n_trials=2):
        spec = driver.Spec("snn", grid_nxcsf.ENV, cfg, None)
        driver.run_specs("t", "tiny", [spec], out, n_seeds=1, n_trials=n_trials, progress=False)
        return capsys.readouterr().out

    run(config.replace(snn_kernel="xla"))
    assert "skipping" in run(config.replace(snn_kernel="auto", snn_kernel_threads=1))

    # The settings the reuse check reads from the stored entry still tell a real setting apart
    # (a changed setting rerun end to end: test_finished_result_for_other_settings_is_rerun...).
    def settings(cfg):
        return driver.entry_settings({"config": driver.as_json(cfg)})[0]

    entry = json.loads((out / "summary.json").read_text())["configs"]["snn"]
    stored = driver.entry_settings(entry)[0]
    assert stored == settings(config.replace(snn_kernel="auto", snn_kernel_threads=1))
    assert stored != settings(config.replace(snn_kernel="xla", N=61))


def test_finished_result_for_other_env_params_is_rerun_not_reused(tmp_path, capsys):
    """Env params are part of the settings: a result for another trial cap is not reused, and a
    result from before env params were recorded is reused only where the spec asks for defaults."""
    out = tmp_path / "res"
    config = grid_nxcsf.make_config("mlp", 60, 4)

    def run(params):
        spec = driver.Spec("mlp", grid_nxcsf.ENV, config, params)
        driver.run_specs("t", "tiny", [spec], out, n_seeds=1, n_trials=2, progress=False)
        return capsys.readouterr().out

    def strip_env_params():
        summary = json.loads((out / "summary.json").read_text())
        del summary["configs"]["mlp"]["env_params"]
        (out / "summary.json").write_text(json.dumps(summary))

    run(None)  # the env's default params
    strip_env_params()
    assert "skipping" in run(None)
    assert "for other settings; rerunning" in run(GridParams(max_steps=40))
    stored = json.loads((out / "summary.json").read_text())["configs"]["mlp"]["env_params"]
    assert stored["max_steps"] == 40
    assert "skipping" in run(GridParams(max_steps=40))
    strip_env_params()
    assert "for other settings; rerunning" in run(GridParams(max_steps=40))
    # An env-param field added after the result was stored counts as its default: reused for
    # the default, rerun for any other value.
    summary = json.loads((out / "summary.json").read_text())
    del summary["configs"]["mlp"]["env_params"]["max_steps"]
    (out / "summary.json").write_text(json.dumps(summary))
    assert "skipping" in run(None)
    assert "for other settings; rerunning" in run(GridParams(max_steps=40))


def test_reading_options_combine_into_named_configurations():
    """--mutation-scale both --eps0 both: four configurations, each reading's fields set only where
    its suffix says so, the default combination first under the bare name."""
    ap = grid_nxcsf.experiment_parser(None, "q", "p", population=True)
    grid_nxcsf.add_reading_options(ap)
    args = ap.parse_args(["--mutation-scale", "both", "--eps0", "both"])
    variants = dict(grid_nxcsf.reading_variants(args))
    assert list(variants) == ["", "-eps0lit", "-mu", "-mu-eps0lit"]
    base = grid_nxcsf.make_config("snn", 100, 4)
    for suffix, overrides in variants.items():
        config = grid_nxcsf.make_config("snn", 100, 4, **overrides)
        assert config.eps0_relative == ("eps0lit" not in suffix)
        assert config.eps0_abs == (0.005 if "eps0lit" in suffix else 5.0)
        assert config.mutation_scale == ("mu" if "-mu" in suffix else "fixed")
        changed = {k for k, v in dataclasses.asdict(config).items() if getattr(base, k) != v}
        assert changed == set(overrides)
    defaults = ap.parse_args([])
    assert grid_nxcsf.reading_variants(defaults) == [("", {})]


def test_explore_reading_is_offered_without_tcs_only():
    """--explore both: the default explore selection under the bare name, the other under its
    suffix with only explore_selection changed; the TCS scripts (tcs=True) do not offer it."""
    ap = grid_nxcsf.experiment_parser(None, "q", "p", population=True)
    grid_nxcsf.add_reading_options(ap)
    variants = dict(grid_nxcsf.reading_variants(ap.parse_args(["--explore", "both"])))
    default = XCSFConfig.explore_selection
    other = ({"roulette", "uniform"} - {default}).pop()
    assert variants == {"": {}, f"-explore{other}": {"explore_selection": other}}
    tcs_ap = grid_nxcsf.experiment_parser(None, "q", "p", population=True)
    grid_nxcsf.add_reading_options(tcs_ap, tcs=True)
    with pytest.raises(SystemExit):
        tcs_ap.parse_args(["--explore", "uniform"])


def _two_specs() -> list:
    return [
        driver.Spec(net, grid_nxcsf.ENV, grid_nxcsf.make_config(net, 100, 4))
        for net in ("snn", "mlp")
    ]


def test_eps0_abs_sets_the_threshold_of_every_configuration_and_refuses_bad_values():
    """--eps0-abs X (an ablation of SPEC 8.1): every spec's eps0 becomes X in payoff units and
    nothing else changes; without it the specs are untouched."""
    ap = grid_nxcsf.experiment_parser(None, "q", "p", population=True)
    grid_nxcsf.add_reading_options(ap)
    specs = _two_specs()
    assert driver.with_eps0_abs(specs, ap.parse_args([])) == specs
    changed = driver.with_eps0_abs(specs, ap.parse_args(["--eps0-abs", "50"]))
    for before, after in zip(specs, changed, strict=True):
        assert after.config.eps0_abs == 50.0 and after.config.eps0_relative is False
        assert after.config.replace(eps0=before.config.eps0, eps0_relative=True) == before.config
        assert (after.name, after.env) == (before.name, before.env)
    for bad in ("0", "-5", "nan", "inf"):
        with pytest.raises(ValueError, match="--eps0-abs must be a finite number > 0"):
            grid_nxcsf.main([*TINY, "--eps0-abs", bad])
    with pytest.raises(ValueError, match="leave --eps0 at its default"):
        grid_nxcsf.main([*TINY, "--eps0-abs", "50", "--eps0", "literal"])


def test_mu_max_sets_the_ceiling_of_every_configuration_and_refuses_bad_values():
    """--mu-max X (an ablation of SPEC 3.2's clamp): every spec's mu_max becomes X and nothing
    else changes; without it the specs are untouched; the config refuses values outside
    [rate_min, 1] with an error naming mu_max."""
    ap = grid_nxcsf.experiment_parser(None, "q", "p", population=True)
    specs = _two_specs()
    assert driver.with_mu_max(specs, ap.parse_args([])) == specs
    changed = driver.with_mu_max(specs, ap.parse_args(["--mu-max", "0.05"]))
    for before, after in zip(specs, changed, strict=True):
        assert after.config == before.config.replace(mu_max=0.05)
        assert (after.name, after.env) == (before.name, before.env)
    for bad in ("0", "1.5", "nan"):
        with pytest.raises(ValueError, match="mu_max"):
            grid_nxcsf.main([*TINY, "--mu-max", bad])


def test_tcs_ablations_are_offered_to_tcs_scripts_only():
    """--membranes (SPEC 2.7 ablation) and --reselection (SPEC 4.8 ablation) exist only where
    add_reading_options is told tcs=True; 'reset' sets tcs_membranes under the '-memreset'
    suffix, 'member' tcs_reselection under '-bymember'."""
    plain = grid_nxcsf.experiment_parser(None, "q", "p", population=True)
    grid_nxcsf.add_reading_options(plain)
    with pytest.raises(SystemExit):
        plain.parse_args(["--membranes", "reset"])
    ap = grid_nxcsf.experiment_parser(None, "q", "p", population=True)
    grid_nxcsf.add_reading_options(ap, tcs=True)
    variants = dict(grid_nxcsf.reading_variants(ap.parse_args(["--membranes", "both"])))
    assert variants == {"": {}, "-memreset": {"tcs_membranes": "reset"}}
    # an MLP has no membranes: no "-memreset" run that would repeat its own
    mlp = dict(grid_nxcsf.reading_variants(ap.parse_args(["--membranes", "both"]), "mlp"))
    assert mlp == {"": {}}
    variants = dict(grid_nxcsf.reading_variants(ap.parse_args(["--reselection", "member"])))
    assert variants == {"-bymember": {"tcs_reselection": "member"}}
    with pytest.raises(SystemExit):
        plain.parse_args(["--reselection", "member"])


def test_spiking_input_ablation_applies_to_spiking_configurations_only():
    """--snn-input (SPEC 2.4 ablation) is offered without TCS too; 'current' sets snn_input under
    the '-inputcurrent' suffix for a spiking net, and an MLP keeps the default alone."""
    ap = grid_nxcsf.experiment_parser(None, "q", "p", population=True)
    grid_nxcsf.add_reading_options(ap)
    args = ap.parse_args(["--snn-input", "both", "--mutation-scale", "both"])
    snn = dict(grid_nxcsf.reading_variants(args, "snn"))
    assert snn[""] == {} and snn["-inputcurrent"] == {"snn_input": "current"}
    assert set(snn) == {"", "-inputcurrent", "-mu", "-mu-inputcurrent"}
    assert set(dict(grid_nxcsf.reading_variants(args, "mlp"))) == {"", "-mu"}
    assert grid_nxcsf.make_config("snn", 100, 4, **snn["-inputcurrent"]).snn_input == "current"


def test_first_seed_runs_later_seeds_alone_and_counts_as_a_setting(tmp_path, capsys):
    """--first-seed 1 --seeds 1 runs seed 1 only, with the curves seed 1 has in a 2-seed run
    (seeds are independent of batching); a result for seed 1 is not reused for seed 0."""
    both, alone = tmp_path / "both", tmp_path / "alone"
    base = [*TINY, "--net", "mlp"]
    grid_nxcsf.main([*base, "--out", str(both)])
    one = [*base, "--seeds", "1", "--first-seed", "1", "--out", str(alone)]  # last --seeds wins
    grid_nxcsf.main(one)
    assert json.loads((alone / "summary.json").read_text())["configs"]["mlp"]["seeds"] == [1]
    b, a = np.load(both / "mlp_curves.npz"), np.load(alone / "mlp_curves.npz")
    assert list(a["seeds"]) == [1]
    for k in b.files:
        if k != "seeds":
            np.testing.assert_array_equal(a[k][0], b[k][1], err_msg=k)
    capsys.readouterr()
    grid_nxcsf.main(one)
    assert "skipping" in capsys.readouterr().out
    grid_nxcsf.main([*base, "--seeds", "1", "--out", str(alone)])
    assert "for other settings; rerunning" in capsys.readouterr().out
    with pytest.raises(ValueError, match="first_seed"):
        grid_nxcsf.main([*base, "--first-seed", "-1", "--out", str(alone)])
