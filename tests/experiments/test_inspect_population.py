"""The population diagnostics on a tiny grid run: figures in range and V* from SPEC 5.2."""

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.gridworld import GridParams
from experiments.analysis import inspect_population
from jaxlcs import ga, networks, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import empty, random_networks
from jaxlcs.runner import Run


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    config = XCSFConfig(net="mlp", N=60, max_hidden=4)
    params = GridParams(max_steps=30)  # a short greedy trial
    run = Run("gridworld", config, seeds=[3], n_trials=2, env_params=params)
    run.run(progress=False)
    path = tmp_path_factory.mktemp("inspect") / "mlp.final.ckpt"
    run.save(path)
    return path


def test_report_figures_are_in_range_and_v_star_starts_at_the_probe_optimum(ckpt, capsys):
    (seed,) = inspect_population.main([str(ckpt), "--states", "16"])
    assert "max PA / V*" in capsys.readouterr().out
    stored = json.loads(ckpt.with_suffix(".inspect.json").read_text())["seeds"][0]
    assert stored["seed"] == 3 and stored["macroclassifiers"] == seed["macroclassifiers"]
    g = seed["generality"]
    assert g.shape == (seed["macroclassifiers"],) and np.all((g >= 0) & (g <= 1))
    q = [seed["generality_quantiles"][k] for k in ("0.1", "0.25", "0.5", "0.75", "0.9")]
    assert q == sorted(q)
    assert seed["broad_share"] == pytest.approx(np.mean(g >= inspect_population.BROAD))
    pop = Run.load(ckpt).state.pop
    exp = np.asarray(pop.exp[0])[np.asarray(pop.alive[0])]
    assert seed["experience_median"] == np.median(exp)
    assert seed["never_reinforced_share"] == pytest.approx(np.mean(exp == 0))
    # Who holds the fitness, against the host reference of the deletion votes (jaxlcs.ga).
    cfg = Run.load(ckpt).config
    alive = np.asarray(pop.alive[0])
    num, fit, err = (np.asarray(getattr(pop, k)[0])[alive] for k in ("num", "fitness", "error"))
    votes = ga.deletion_votes(
        *(np.asarray(getattr(pop, k)[0]) for k in ("as_size", "num", "fitness", "exp", "alive")),
        cfg.theta_del,
        cfg.delta,
    )[alive]
    assert seed["accurate_share"] == pytest.approx(np.mean(err < cfg.eps0_abs))
    for name, (lo, hi) in inspect_population.EXPERIENCE_BINS.items():
        m = (exp >= lo) & (exp <= hi)
        b = seed["by_experience"][name]
        assert b["share"] == pytest.approx(m.mean())
        assert b["fitness_share"] == pytest.approx(fit[m].sum() / fit.sum(), abs=1e-6)
        assert b["vote_share"] == pytest.approx(votes[m].sum() / votes.sum(), rel=1e-4, abs=1e-6)
    assert seed["drops"] == {}  # not a TCS run
    trial = seed["greedy_trial"]
    assert trial["mode"] == "probe" and len(trial["observations"]) == trial["steps"]
    # The probe starts 28 or 29 moves from the goal (SPEC 5.2), so V* = 1000 * 0.95^(n* - 1).
    assert min(abs(trial["v_star"][0] - 1000 * 0.95**n) for n in (27, 28)) < 1e-6 * 1000


def _average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n with ties given their mean rank."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        ranks[x == v] = ranks[x == v].mean()
    return ranks


def test_fitness_holders_bins_and_rank_correlation():
    """Hand-made arrays: the bins split by updates, the shares are of macroclassifiers, fitness
    and votes, and the correlation is Spearman's over the reinforced classifiers only."""
    experience = np.array([0, 0, 1, 5, 9, 10, 49, 50, 120, 7])
    num = np.array([1, 2, 1, 1, 3, 1, 1, 2, 1, 1])
    fitness = np.array([0.5, 0.1, 0.9, 0.8, 0.9, 0.3, 0.2, 0.2, 0.05, 0.6])
    error = np.array([1.0, 9.0, 2.0, 4.9, 5.0, 30.0, 7.0, 60.0, 80.0, 3.0])
    votes = np.array([1.0, 2.0, 1.0, 1.0, 3.0, 1.0, 1.0, 40.0, 50.0, 1.0])
    h = inspect_population.fitness_holders(experience, num, fitness, error, votes, 5.0)
    assert h["accurate_share"] == pytest.approx(0.4)  # errors 1, 2, 4.9 and 3; 5 is not < 5
    assert {k: b["share"] for k, b in h["by_experience"].items()} == pytest.approx(
        {"0": 0.2, "1-9": 0.4, "10-49": 0.2, "50+": 0.2}
    )
    assert h["by_experience"]["50+"]["fitness_share"] == pytest.approx(0.25 / fitness.sum())
    assert h["by_experience"]["50+"]["vote_share"] == pytest.approx(90 / votes.sum())
    r = experience > 0
    a, b = _average_ranks(experience[r]), _average_ranks((fitness / num)[r])
    assert h["experience_fitness_spearman"] == pytest.approx(np.corrcoef(a, b)[0, 1])
    assert h["experience_fitness_spearman"] < 0  # the unfit old ones, as at the paper's N
    flat = inspect_population.fitness_holders(experience, num, 0.5 * num, error, votes, 5.0)
    assert np.isnan(flat["experience_fitness_spearman"])  # F/num all equal: no correlation
    counters = {"drop_timeout": [9, 0], "drop_none_match": [1, 0], "drop_roulette": [0, 0]}
    assert inspect_population.drop_shares(counters, 0) == {
        "timeout": 0.9,
        "none_match": 0.1,
        "roulette": 0.0,
    }
    assert inspect_population.drop_shares(counters, 1) == {}


@pytest.mark.parametrize("net", ["mlp", "snn"])
def test_flicker_counts_output_changes_over_repeated_evaluations(net):
    """Against a plain loop of `networks.evaluate` on each state, membranes carried: the share of
    consecutive evaluations whose decoded action / match bit differ. The MLP has no state, so
    it never flickers; random spiking networks do."""
    config = XCSFConfig(net=net, max_hidden=3)
    nets, _ = random_networks(jax.random.PRNGKey(5), 50, config, 2, n_hidden=3)
    states = jax.random.uniform(jax.random.PRNGKey(6), (2, 2))
    table = xcsf.decode_table("gridworld")
    act, match = (
        np.asarray(a) for a in inspect_population._flicker(config, 2)(nets, table, states)
    )
    want_act, want_match = np.zeros((2, 50)), np.zeros((2, 50))
    for i, x in enumerate(states):
        mem = networks.initial_state(net, 50, 2, config)
        outs = []
        for _ in range(inspect_population.REPEATS):
            high, mem = networks.evaluate(net, nets, x, mem, config)
            outs.append(
                (np.asarray(table[networks.decode(high)]), np.asarray(networks.matches(high)))
            )
        for a, b in zip(outs, outs[1:], strict=False):
            want_act[i] += (a[0] != b[0]) / (len(outs) - 1)
            want_match[i] += (a[1] != b[1]) / (len(outs) - 1)
    np.testing.assert_allclose(act, want_act, atol=1e-6)
    np.testing.assert_allclose(match, want_match, atol=1e-6)
    if net == "mlp":
        assert act.max() == 0 and match.max() == 0
    else:
        assert act.max() > 0


def test_generality_agrees_with_matching_each_state_alone(ckpt):
    run = Run.load(ckpt)
    states = inspect_population.sample_states(run, 8)
    profile = inspect_population.match_profile(run, 0, states)
    one = jax.tree.map(lambda a: a[0], run.state.pop)
    alive = np.asarray(one.alive)
    k = run.kernels
    by_state = [
        np.asarray(xcsf.match_and_act(one.net, one.alive, x, k.table, run.config)[0])[alive]
        for x in states
    ]
    np.testing.assert_allclose(profile["generality"], np.mean(by_state, axis=0))


def test_bad_arguments_raise(tmp_path, ckpt):
    with pytest.raises(ValueError, match="--states"):
        inspect_population.main([str(ckpt), "--states", "0"])
    with pytest.raises(ValueError, match="does not exist"):
        inspect_population.main([str(tmp_path / "none.ckpt")])


def test_random_profile_shares_and_covering_favours_general_networks():
    prof = inspect_population.main(["--random", "snn", "--n-random", "300", "--states", "16"])
    shares = [prof[k] for k in ("everywhere", "nowhere", "specific")]
    assert all(0 <= v <= 1 for v in shares) and sum(shares) <= 1 + 1e-9
    # Covering keeps a network with probability = its generality, so it over-samples the
    # networks that match everywhere.
    assert prof["everywhere_among_covered"] >= prof["everywhere"]


@pytest.mark.slow
def test_set_profile_reads_sets_and_parents_from_the_population(tmp_path, capsys):
    # The GA fires at every reinforcement (theta_ga = 0) but constructivism all but never
    # (psi <= 0.0005 at birth), so every classifier, and so every set and parent, has 2 hidden
    # neurons; a classifier looked up in the wrong state or slot would show as a dead slot's 0.
    config = XCSFConfig(
        net="mlp",
        N=40,
        max_hidden=3,
        initial_hidden=2,
        theta_ga=0.0,
        rate_init_max=(1.0, 0.0005, 1.0, 1.0),
    )
    run = Run("gridworld", config, seeds=[0], n_trials=2, env_params=GridParams(max_steps=20))
    run.run(progress=False)
    profile = inspect_population.set_profile(run, 0, n_trials=2)
    assert profile["parents"] > 0 and profile["parents"] % 2 == 0
    for stage in ("population", "formed", "reinforced", "parent"):
        assert profile[f"{stage}_hidden"] == 2.0, stage
    assert profile["formed_set_size"] >= 1 and profile["reinforced_set_size"] >= 1
    assert np.isnan(profile["leave_action"])  # no TCS sets to leave
    assert all(r["steps"] == 0 for r in profile["reselection_by_step"])
    events = [v["events"] for v in profile["ga_sets"].values()]
    assert 0 < sum(events) <= profile["parents"] // 2  # one pair of parents per GA event
    assert all(v["hidden"] == 2.0 for v in profile["ga_sets"].values() if v["events"])
    path = tmp_path / "ga.final.ckpt"
    run.save(path)
    (seed,) = inspect_population.main([str(path), "--states", "4", "--set-trials", "1"])
    assert seed["sets"]["trials"] == 1
    assert "over 1 explore trials" in capsys.readouterr().out
    with pytest.raises(ValueError, match="set-trials"):
        inspect_population.main([str(path), "--parent-trials", "-1"])


def test_tcs_leavers_are_split_and_the_reselection_is_recorded():
    """Four members of a continuing set, MLPs whose outputs are their biases (no enabled links):
    A (2 hidden neurons) and D (none) match and advocate action 0 (H, H); B does not match
    (don't-match neuron high); C (none) matches and advocates action 3 (L, L). Action 0 is
    re-selected, so A and D stay, B left by not matching and C by not advocating it. Of the three
    matching members, 2/3 advocate the chosen action; a headcount-proportional choice would pick
    a share of (2/3)^2 + (1/3)^2 = 5/9 on average; the stayers' mean hidden (1) is 1/3 above the
    matching members' (2/3)."""
    config = XCSFConfig(net="mlp", N=10, max_hidden=2, tcs=True)
    pop = empty(config, 2, 4)
    h = config.max_hidden
    outputs = np.array(
        [[5.0, 5.0, -5.0], [5.0, 5.0, 5.0], [-5.0, -5.0, -5.0], [5.0, 5.0, -5.0]], np.float32
    )  # (out1, out2, don't match) biases of A, B, C, D
    bias = pop.net.bias.at[:4, h:].set(outputs)
    node_alive = pop.net.node_alive.at[:4].set(False).at[0].set(True)
    pop = pop.replace(
        net=pop.net.replace(bias=bias, node_alive=node_alive),
        alive=pop.alive.at[:4].set(True),
        num=pop.num.at[:4].set(1),
    )
    members = jnp.zeros(pop.capacity, bool).at[:4].set(True)
    stay = jnp.zeros(pop.capacity, bool).at[jnp.array([0, 3])].set(True)
    leave = {"member_steps": 0, "no_match": 0, "action": 0, "choices": []}
    env, _ = envs.make("gridworld")
    kernels = xcsf.Kernels(env, GridParams(), config, probes=False)
    sums = jax.jit(functools.partial(inspect_population._leaver_sums, kernels))(
        members, pop, jnp.array([0.3, 0.6]), None, stay, jnp.int32(0)
    )
    inspect_population._add_leavers(leave, np.asarray(sums), age=2, action=0)
    (choice,) = leave.pop("choices")
    assert leave == {"member_steps": 4, "no_match": 1, "action": 1}
    assert choice[0] == 2
    np.testing.assert_allclose(choice[1:], [2 / 3, 5 / 9, 1 / 3], rtol=1e-6)
    by_step = inspect_population._reselections([choice, (2, 1.0, 0.5, 0.0)], steps=4)
    assert [r["steps"] for r in by_step] == [0, 2, 0]
    np.testing.assert_allclose(
        [by_step[1][k] for k in ("chosen_share", "proportional_share", "hidden_shift")],
        [(2 / 3 + 1) / 2, (5 / 9 + 0.5) / 2, 1 / 6],
        rtol=1e-6,
    )
    assert np.isnan(by_step[0]["chosen_share"])


def test_set_lives_follow_each_set_from_formation_to_its_end():
    """A set formed by slots 0-2 (1, 2, 3 hidden neurons) that shrinks to slot 2 alone counts as
    ending alone, formed at 2.0 and survived by 3, shifted +1 one step on; a set of slots 1 and 3
    (2 and 1 neurons) that ends at the trial's end with both does not end alone."""
    node_alive = np.zeros((4, 3), bool)
    for i, n in enumerate((1, 2, 3, 1)):
        node_alive[i, :n] = True

    def state(members):  # the set's size and hidden sum after a step
        rows = np.isin(np.arange(4), members)
        return int(rows.sum()), int(node_alive[rows].sum())

    lives = inspect_population._SetLives(steps=3)
    lives.step(*state([0, 1, 2]), is_formation=True, done=False)  # [A] forms
    lives.step(*state([2]), is_formation=False, done=False)  # two leave
    lives.step(*state([1, 3]), is_formation=True, done=False)  # it ends; a new set forms
    lives.step(*state([]), is_formation=False, done=True)  # the trial ends with two members
    report = lives.report()
    assert report["sets_followed"] == 2 and report["sets_ending_alone"] == 1
    assert report["alone_formed_hidden"] == 2.0 and report["alone_survivor_hidden"] == 3.0
    assert report["hidden_shift_by_step"][:2] == [0.0, 1.0]
    assert np.isnan(report["hidden_shift_by_step"][2])
    assert report["members_by_step"][:2] == [2.5, 1.0]
