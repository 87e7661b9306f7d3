"""The TCS experiment scripts end to end on tiny profiles: configs, files, table, skip, resume."""

import argparse
import dataclasses
import json

import jax
import numpy as np
import pytest

import envs
from envs.khepera import KheperaParams
from envs.khepera.env import FORWARD, LEFT, RIGHT
from experiments import driver, grid_tcs, grid_tcs_small_step, khepera, mountain_car
from jaxlcs.runner import Run

TINY = ["--trials", "4", "--N", "60", "--seeds", "2", "--max-hidden", "4", "--no-progress"]


def _summary(out):
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_grid_tcs_tiny_writes_results_with_formations_and_skips(tmp_path, capsys):
    out = tmp_path / "tcs"
    grid_tcs.main([*TINY, "--net", "snn", "--time-base", "both", "--out", str(out)])
    summary = _summary(out)
    assert set(summary["configs"]) == {"snn", "snn-steps"}
    for name, base in (("snn", "formations"), ("snn-steps", "steps")):
        entry = summary["configs"][name]
        assert entry["config"]["tcs"] is True and entry["config"]["tcs_time_base"] == base
        assert entry["config"]["timeout"] == 20 and entry["config"]["phi"] == 0.45
        assert "final_exploit_formations" in entry["metrics"]
        assert len(entry["counters"]["drop_timeout"]) == 2  # TCS resolution counts per seed
        curves = np.load(out / f"{name}_curves.npz")
        assert curves["exploit_formations"].shape == (2, 2)
        # A trial forms at least one [M] and no more [M]s than moves.
        f, s = curves["exploit_formations"], curves["exploit_steps"]
        assert np.all((f >= 1) & (f <= s))
        assert (out / f"{name}.final.ckpt").exists() and not (out / f"{name}.ckpt").exists()
    assert "stability" in capsys.readouterr().out
    grid_tcs.main([*TINY, "--net", "snn", "--time-base", "both", "--out", str(out)])
    assert "finished earlier, skipping" in capsys.readouterr().out


def test_grid_tcs_resumes_an_interrupted_configuration(tmp_path, capsys):
    out = tmp_path / "tcs"
    out.mkdir()
    config = grid_tcs.make_config("mlp", 60, 4)
    run = Run(grid_tcs.ENV, config, seeds=[0, 1], n_trials=4)
    while run.trials_done.min() < 2:
        run.step()
    run.save(out / "mlp.ckpt")
    grid_tcs.main([*TINY, "--net", "mlp", "--out", str(out)])
    assert "resuming" in capsys.readouterr().out
    assert _summary(out)["configs"]["mlp"]["seeds"] == [0, 1]


@pytest.mark.slow
def test_grid_tcs_phi_is_an_ablation_in_the_settings(tmp_path, capsys):
    out = tmp_path / "tcs"
    one = ["--trials", "2", "--N", "60", "--seeds", "1", "--max-hidden", "2", "--no-progress"]
    grid_tcs.main([*one, "--net", "mlp", "--phi", "0", "--out", str(out)])
    assert _summary(out)["configs"]["mlp"]["config"]["phi"] == 0.0
    # Another phi is other settings: the finished result is not reused.
    grid_tcs.main([*one, "--net", "mlp", "--out", str(out)])
    assert "for other settings; rerunning" in capsys.readouterr().out
    assert _summary(out)["configs"]["mlp"]["config"]["phi"] == 0.45
    with pytest.raises(ValueError, match="phi"):
        grid_tcs.main([*one, "--net", "mlp", "--phi", "-0.1", "--out", str(out)])


def test_phi_reaches_every_tcs_config_and_no_baseline():
    specs = grid_tcs_small_step.specs(100, 4, baselines=True)
    assert driver.with_phi(specs, argparse.Namespace(phi=None)) == specs
    changed = driver.with_phi(specs, argparse.Namespace(phi=0.0))
    for before, after in zip(specs, changed, strict=True):
        if before.config.tcs:
            assert after.config == before.config.replace(phi=0.0) and before.config.phi == 0.45
        else:  # the non-TCS baseline has no eq. 7 to change
            assert after == before
    assert [s.name for s in changed if s.config.tcs] == [
        "step0.05",
        "step0.005",
        "mlp-tcs-step0.005",
    ]
    # Every TCS script takes --phi; the config's own check refuses a negative one.
    one = ["--trials", "2", "--N", "60", "--seeds", "1", "--no-progress"]
    with pytest.raises(ValueError, match="phi"):
        grid_tcs_small_step.main([*one, "--phi", "-1"])
    with pytest.raises(ValueError, match="phi"):
        mountain_car.main([*one, "--phi", "-1"])
    with pytest.raises(ValueError, match="phi"):
        khepera.main(["--trials", "2", "--N", "60", "--max-hidden", "8", "--phi", "-1"])


def test_small_step_specs_follow_the_paper():
    specs = {s.name: s for s in grid_tcs_small_step.specs(100, 4, baselines=True)}
    assert specs["step0.05"].env == "gridworld" and specs["step0.05"].config.timeout == 20
    small = specs["step0.005"]
    assert small.env == "gridworld-small-step" and small.config.timeout == 200
    assert small.config.tcs and small.config.net == "snn"
    assert not specs["snn-xcs-step0.005"].config.tcs
    assert specs["mlp-tcs-step0.005"].config.net == "mlp"
    assert specs["mlp-tcs-step0.005"].config.timeout == 200


@pytest.mark.slow
def test_small_step_tiny_run(tmp_path):
    out = tmp_path / "small"
    grid_tcs_small_step.main([*TINY, "--out", str(out)])
    assert set(_summary(out)["configs"]) == {"step0.05", "step0.005"}


@pytest.mark.slow
def test_mountain_car_tiny_has_no_probes(tmp_path, capsys):
    out = tmp_path / "mc"
    mountain_car.main([*TINY, "--out", str(out), "--policy-starts", "1", "--snn-input", "both"])
    configs = _summary(out)["configs"]
    assert configs["snn-inputcurrent"]["config"]["snn_input"] == "current"
    assert configs["snn"]["config"]["snn_input"] == "neurons"
    entry = configs["snn"]
    # The final policy against push-with-velocity from one start per seed, for each config.
    assert len(entry["policy"]) == 2 and len(configs["snn-inputcurrent"]["policy"]) == 2
    for r in entry["policy"]:
        assert r["starts"] == 1 and r["formations"] >= 1
        assert 0 < r["reference_steps"] < 200 and 1 <= r["steps"] <= 1000
        assert r["goal_share"] == (r["steps"] < 1000)
        assert all(0 <= r[k] <= 1 for k in ("agreement", "no_push_share"))
    text = capsys.readouterr().out
    assert "push-with-velocity" in text
    assert "\nstability" not in text  # no stability rows (by moves or formations) without probes
    assert "\nmutation " in text
    assert entry["probes"] is False and entry["env"] == "mountain-car"
    assert entry["config"]["timeout"] == 200
    assert entry["metrics"]["stability"]["n"] == 0  # no probe start, no time to stability
    curves = np.load(out / "snn_curves.npz")
    assert curves["exploit_formations"].shape == (2, 2)


def test_push_with_velocity_reaches_the_goal_inside_one_timeout_from_any_start():
    """The reference of `mountain_car.policy_report`: one [M] (200 steps) can cover every trial."""
    import jax

    import envs

    env, params = envs.make("mountain-car")
    starts = [env.state_at(-0.5, 0.0), env.state_at(-1.2, 0.0), env.state_at(0.49, -0.07)]
    starts += [env.reset(k, params)[1] for k in jax.random.split(jax.random.PRNGKey(3), 32)]
    steps = [mountain_car.push_with_velocity(s, params) for s in starts]
    assert max(steps) < 200 and min(steps) >= 1
    assert mountain_car.reference_action(0.0) == mountain_car.PUSH_RIGHT
    assert mountain_car.reference_action(-1e-3) == mountain_car.PUSH_LEFT
    with pytest.raises(ValueError, match="policy-starts"):
        mountain_car.main([*TINY, "--policy-starts", "-1"])


def test_khepera_config_follows_the_paper():
    cfg = khepera.make_config(3000, 16)
    assert cfg.tcs and cfg.net == "snn" and cfg.N == 3000
    assert cfg.initial_hidden == 6 and cfg.birth_link_p == 0.5
    assert cfg.rate_init_max == (0.02, 0.02, 1.0, 0.02)
    assert (cfg.phi, cfg.rho, cfg.timeout) == (0.45, 0.005, 200)
    shares = khepera.switch_shares(
        {
            "action_switches": [68, 0],
            "drop_none_match": [20, 0],
            "drop_roulette": [12, 0],
            "exploit_action_switches": [3, 0],
            "exploit_drop_none_match": [1, 0],
            "exploit_drop_roulette": [0, 0],
        }
    )
    assert shares["recomputed_share"][0] == pytest.approx(0.68)
    assert np.isnan(shares["recomputed_share"][1])
    assert shares["exploit_recomputed"] == [3.0, 0.0] and shares["exploit_dont_match"] == [1.0, 0.0]
    assert shares["exploit_recomputed_share"][0] == pytest.approx(0.75)


def test_khepera_control_period_keeps_the_counts_lengths_in_seconds():
    ap = khepera.parser()
    (paper,) = khepera.make_specs(ap.parse_args(["--paper"]))
    assert paper.env_params == KheperaParams(max_steps=10000)  # the paper's reading unchanged
    assert paper.config == khepera.make_config(3000, 16)
    (long,) = khepera.make_specs(ap.parse_args(["--paper", "--control-period", "0.64"]))
    # 10000 x 64 ms = 640 s, 40 x 64 ms = 2.56 s and 200 x 64 ms = 12.8 s, in 0.64 s periods.
    assert long.env_params == KheperaParams(
        control_period=0.64, max_steps=1000, reverse_max_steps=4
    )
    assert long.config == khepera.make_config(3000, 16, timeout=20)
    args = ap.parse_args(["--control-period", "0.64", "--timeout", "50", "--max-steps", "300"])
    (given,) = khepera.make_specs(args)
    assert (given.config.timeout, given.env_params.max_steps) == (50, 300)
    with pytest.raises(ValueError, match="control-period"):
        khepera.make_specs(ap.parse_args(["--control-period", "-0.064"]))
    with pytest.raises(ValueError, match="timeout"):
        khepera.make_specs(ap.parse_args(["--timeout", "0"]))
    (narrow,) = khepera.make_specs(ap.parse_args(["--paper", "--bumper-half-width", "15"]))
    assert narrow.env_params == KheperaParams(max_steps=10000, bumper_half_width=15.0)
    with pytest.raises(ValueError, match=r"bumper_half_width .*\(0, 90\] degrees"):
        khepera.make_specs(ap.parse_args(["--bumper-half-width", "120"]))
    (turning,) = khepera.make_specs(ap.parse_args(["--paper", "--reverse-turn", "0.75"]))
    assert turning.env_params == KheperaParams(max_steps=10000, reverse_turn=0.75)
    assert (turning.name, turning.env) == ("snn-reverse-turn0.75", "khepera")
    with pytest.raises(ValueError, match=r"reverse_turn .*\(0, 1\]"):
        khepera.make_specs(ap.parse_args(["--reverse-turn", "0"]))


def test_khepera_takes_the_tcs_ablations_side_by_side():
    ap = khepera.parser()
    specs = khepera.make_specs(ap.parse_args(["--paper", "--membranes", "both"]))
    assert [s.name for s in specs] == ["snn", "snn-memreset"]
    assert specs[0].config == khepera.make_config(3000, 16)
    assert specs[1].config == dataclasses.replace(specs[0].config, tcs_membranes="reset")
    assert specs[0].env_params == specs[1].env_params
    assert [khepera.trajectory_file(s.name) for s in specs] == [
        "trajectory.png",
        "trajectory-snn-memreset.png",
    ]
    with pytest.raises(SystemExit):  # argparse refuses an unknown choice
        ap.parse_args(["--membranes", "sometimes"])
    # --net both adds the MLP baseline with the same settings (no membranes to reset)
    specs = khepera.make_specs(ap.parse_args(["--paper", "--net", "both", "--membranes", "both"]))
    assert [s.name for s in specs] == ["snn", "snn-memreset", "mlp"]
    assert specs[2].config == dataclasses.replace(specs[0].config, net="mlp")
    assert khepera.trajectory_file("mlp") == "trajectory-mlp.png"


def test_khepera_bump_inputs_is_an_env_of_its_own_with_the_same_settings():
    ap = khepera.parser()
    plain = khepera.make_specs(ap.parse_args(["--paper", "--net", "both"]))
    specs = khepera.make_specs(ap.parse_args(["--paper", "--net", "both", "--bump-inputs"]))
    assert [s.name for s in specs] == ["snn-bump-inputs", "mlp-bump-inputs"]
    assert {s.env for s in specs} == {"khepera-bump-inputs"} and plain[0].env == "khepera"
    assert [(s.config, s.env_params) for s in specs] == [(s.config, s.env_params) for s in plain]
    assert khepera.trajectory_file(specs[0].name) == "trajectory-snn-bump-inputs.png"


@pytest.mark.slow
def test_khepera_bump_inputs_tiny_run_learns_on_eight_inputs(tmp_path):
    out = tmp_path / "kh"
    khepera.main(["--trials", "2", "--N", "40", "--max-steps", "60", "--no-progress",
                  "--bump-inputs", "--out", str(out)])  # fmt: skip
    entry = _summary(out)["configs"]["snn-bump-inputs"]
    assert (
        entry["env"] == "khepera-bump-inputs" and (out / "trajectory-snn-bump-inputs.png").exists()
    )
    run = Run.load(out / "snn-bump-inputs.final.ckpt")
    assert run.n_inputs == 8 and run.env_name == "khepera-bump-inputs"


@pytest.mark.slow
def test_khepera_tiny_run_writes_switches_and_trajectory(tmp_path):
    out = tmp_path / "kh"
    khepera.main(["--trials", "2", "--N", "40", "--max-steps", "60", "--no-progress",
                  "--reference", "2", "--out", str(out)])  # fmt: skip
    entry = _summary(out)["configs"]["snn"]
    # Two reference trials under the run's 60-period cap; the periods count a bump's reverse,
    # which the last step can carry past the cap (envs.khepera.env).
    ref = entry["reference"]
    cap = 60 + KheperaParams().reverse_max_steps
    assert ref["trials"] == 2 and len(ref["periods"]) == 2 and max(ref["periods"]) <= cap
    assert ref["timeout"] == 200 and ref["mean_goal"] == np.mean(ref["goal"])
    floor = entry["waypoint"]  # the pose-reading floor, over the same two starts
    assert floor["policy"] == "waypoint" and ref["policy"] == "reactive"
    assert floor["trials"] == 2 and max(floor["periods"]) <= cap
    assert floor["ir_threshold"] is None and ref["ir_threshold"] == khepera.REFERENCE_IR
    turn = entry["bump_turn"]  # the rule with a turn after each bump, same starts
    assert turn["policy"] == "bump-turn" and turn["ir_threshold"] == khepera.REFERENCE_IR
    assert turn["trials"] == 2 and max(turn["periods"]) <= cap
    assert turn["turn_actions"] == khepera.BUMP_TURN_ACTIONS and ref["turn_actions"] is None
    assert set(entry["switches"]) == {
        f"{p}{k}"
        for p in ("", "exploit_")
        for k in ("recomputed", "dont_match", "recomputed_share")
    }
    assert (out / "trajectory.png").stat().st_size > 0
    (steps,) = entry["trajectory_steps"]  # one seed, one greedy trial
    assert 1 <= steps <= 61


def test_tcs_tables_time_stability_also_by_formations_alone():
    """stability_formations (SPEC 5.2 [A]): a probe is optimal when it takes the fewest [M]
    formations, however many moves. Hand-built curves: 5 probes in 3 formations, then 55 in 2
    formations but one move over n*, so only the formations reading stabilises, at the exploit
    trial that probe 5 follows (index 2 * 5 + 1 = 11)."""
    k = 60
    curves = {
        "probe_opt": np.full(k, 28),
        "probe_steps": np.full(k, 29),
        "probe_goal": np.ones(k, bool),
        "probe_formations": np.array([3] * 5 + [2] * 55),
        "probe_optimal": np.zeros(k, bool),
    }
    final = {"mu": 0.1, "connected": 1.0, "connectivity": 50.0, "macroclassifiers": 10}
    seed = {"curves": curves, "final": final, "time_to_stability": -1, "stabilised": False}
    results = {"seeds": [seed], "probes": True, "n_trials": 120,
               "config": {"tcs": True, "timeout": 20}}  # fmt: skip
    m = driver.per_seed_metrics(results)
    assert m["stability"] == [None] and m["stability_formations"] == [11]
    results["config"]["tcs"] = False
    assert "stability_formations" not in driver.per_seed_metrics(results)
    # A checkpoint from before the probe_goal curve finishes without the column.
    results["config"]["tcs"] = True
    del curves["probe_goal"]
    assert "stability_formations" not in driver.per_seed_metrics(results)


def test_khepera_reference_rule_turns_away_from_the_nearest_wall():
    #        IR 0 (left), IR 2 (front), IR 5 (right), then the three light readings
    obs = np.array(
        [
            [0.0, 0.05, 0.0, 0.3, 0.02, 1.0],  # nothing above 0.05: forward
            [0.4, 0.1, 0.0, 0.0, 0.0, 0.0],  # wall on the left: turn right
            [0.0, 0.1, 0.4, 0.0, 0.0, 0.0],  # wall on the right: turn left
            [0.1, 0.6, 0.2, 0.0, 0.0, 0.0],  # wall ahead: turn right
        ],
        np.float32,
    )
    np.testing.assert_array_equal(khepera.reference_action(obs), [FORWARD, RIGHT, LEFT, RIGHT])
    assert int(khepera.reference_action(obs[1], ir_threshold=0.5)) == FORWARD
    with pytest.raises(ValueError, match="--reference"):
        khepera.main(["--quick", "--reference", "-1"])


def test_khepera_waypoint_policy_steers_for_its_target_round_the_box():
    # poses (x, y, yaw) and targets: ahead, to the left, to the right, behind on the left
    pose = np.array([[0, 0, 0], [0, 0, 0], [0, 0, np.pi / 2], [0, 0, np.pi / 2]], np.float32)
    target = np.array([[1, 0.1], [1, 1], [1, 0], [-1, -0.1]], np.float32)
    got = [int(khepera.waypoint_action(p, t)) for p, t in zip(pose, target, strict=True)]
    assert got == [FORWARD, LEFT, RIGHT, LEFT]
    c = khepera.WAYPOINT_CORNER
    # a start nearer the left wall goes round the box's upper-left corner, else its lower-right
    np.testing.assert_allclose(khepera.waypoint_corner(np.array([-0.95, -0.6, 0.0])), [-c, c])
    np.testing.assert_allclose(khepera.waypoint_corner(np.array([-0.6, -0.95, 0.0])), [c, -c])
    assert c > 0.4 + 0.035  # clear of the box's corner by more than the body's radius
    with pytest.raises(ValueError, match="policy must be one of"):
        khepera.reference_report(KheperaParams(), 1, policy="oracle")
    with pytest.raises(ValueError, match="turn_actions must be >= 1"):
        khepera.reference_report(KheperaParams(), 1, policy="bump-turn", turn_actions=0)


def test_bump_turn_turns_away_from_the_bumper_that_fired():
    # [B1 front-left, B2 front-right]: away from B2 is left; from B1, or head-on, right.
    got = [int(khepera.bump_turn(np.array(b))) for b in ([0, 1], [1, 0], [1, 1])]
    assert got == [LEFT, RIGHT, RIGHT]
    # The random variant: only left or right, both about half the time (200 keys: 5 sigma).
    turns = [int(khepera.bump_turn_random(jax.random.PRNGKey(k))) for k in range(200)]
    assert set(turns) == {LEFT, RIGHT} and abs(turns.count(LEFT) - 100) < 5 * np.sqrt(50)
    # The random-set floor's action for a new set: each of the three about a third of the time.
    acts = [int(khepera.random_action(jax.random.PRNGKey(k))) for k in range(300)]
    for a in (FORWARD, LEFT, RIGHT):
        assert abs(acts.count(a) - 100) < 5 * np.sqrt(300 * (1 / 3) * (2 / 3))


@pytest.mark.slow
def test_khepera_waypoint_floor_reaches_the_goal_in_few_formations():
    """The pose-reading floor from 2 starts: to the goal, each set ending only at a timeout or a
    bump, over at least the straight-line distance to the goal line at full speed."""
    params = KheperaParams()
    r = khepera.reference_report(params, 2, timeout=200, policy="waypoint")
    assert r["goal"] == [True, True]
    # wheel radius 7.5 mm; the per-action slip factors are 1 + N(0, slip_sigma)
    per_period = params.v_max * 0.0075 * params.control_period * (1 + 3 * params.slip_sigma)
    for key, periods, bumps, formations in zip(
        range(2), r["periods"], r["bumps"], r["formations"], strict=True
    ):
        _, state = envs.make("khepera")[0].reset(jax.random.split(jax.random.PRNGKey(key))[1],
                                                 params)  # fmt: skip
        x, y = np.asarray(state.data.qpos[:2])
        assert periods >= (1.6 - x - y) / np.sqrt(2) / per_period
        assert 1 <= formations <= 1 + bumps + periods // 200
        assert formations <= 10  # measured: 4-6 over 24 starts (README, Khepera), the rule's 7-111


@pytest.mark.slow
def test_khepera_bump_turn_random_counts_as_the_others():
    """The random-direction turn after each bump, one start: its sets end at bumps and timeouts
    as the rule's do, and its turn length is recorded."""
    r = khepera.reference_report(KheperaParams(), 1, policy="bump-turn-random", turn_actions=4)
    (periods,), (bumps,), (formations,) = r["periods"], r["bumps"], r["formations"]
    assert bumps <= formations <= 1 + bumps + periods // 200 and formations >= 1
    assert r["turn_actions"] == 4 and r["policy"] == "bump-turn-random"
    assert 0 <= r["repeats"][0] <= max(bumps - 1, 0)


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["forward", "random-set"])
def test_khepera_floors_count_formations_as_the_others(policy):
    """The forward-only and random-set floors, one start of at most 1500 periods, with the
    turning reverse: sets end at bumps and timeouts as the rule's do."""
    params = KheperaParams(max_steps=1500, reverse_turn=0.5)
    r = khepera.reference_report(params, 1, policy=policy)
    (periods,), (bumps,), (formations,) = r["periods"], r["bumps"], r["formations"]
    assert bumps <= formations <= 1 + bumps + periods // 200 and formations >= 1
    assert periods <= 1500 + params.reverse_max_steps and r["policy"] == policy
    assert r["turn_actions"] is None and 0 <= r["repeats"][0] <= max(bumps - 1, 0)


@pytest.mark.slow
def test_khepera_reference_reaches_the_goal_and_counts_formations_as_the_learner():
    """One reference trial (key 0, measured: 1128 periods, 7 bumps, 11 formations). A set ends
    at each bump and after `timeout` actions, so formations lie between the bumps and
    1 + bumps + actions / timeout (the actions are at most the periods)."""
    r = khepera.reference_report(KheperaParams(), 1, timeout=200)
    (periods,), (bumps,), (formations,) = r["periods"], r["bumps"], r["formations"]
    assert r["goal"] == [True]
    # At least the start's [M] and one per bump but a bump on the last step (which forms none).
    assert bumps <= formations <= 1 + bumps + periods // 200 and formations >= 1
    # Bumps after the first can repeat the one before (`repeats_last_bump`); none can be the first.
    (repeats,) = r["repeats"]
    assert 0 <= repeats <= max(bumps - 1, 0)
    if bumps:
        assert r["repeat_share"] == pytest.approx(repeats / bumps)
