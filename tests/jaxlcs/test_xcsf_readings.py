"""The multistep loop's readings against xcsf (issue 38): explore action selection, GA clock."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from jaxlcs import xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import empty, random_networks

N_DRAWS = 40_000


def _frequencies(pa, present, explore, selection):
    keys = jax.random.split(jax.random.PRNGKey(3), N_DRAWS)
    choose = jax.vmap(lambda k: xcsf.choose_action(k, pa, present, explore, selection))
    return np.bincount(np.asarray(choose(keys)), minlength=pa.shape[0]) / N_DRAWS


# PA (100, 300, 0, 600) with action 3 unadvocated; and an all-zero PA with action 1 unadvocated.
CASES = [
    ([100.0, 300.0, 0.0, 600.0], [True, True, True, False]),
    ([0.0, 0.0, 0.0, 0.0], [True, False, True, True]),
]
# Hand-computed: the roulette weighs max(PA, 0) over advocated actions (uniform when all are 0);
# uniform gives each advocated action 1 / (their count).
EXPECTED = {
    "roulette": [[0.25, 0.75, 0.0, 0.0], [1 / 3, 0.0, 1 / 3, 1 / 3]],
    "uniform": [[1 / 3, 1 / 3, 1 / 3, 0.0], [1 / 3, 0.0, 1 / 3, 1 / 3]],
}


@pytest.mark.parametrize("selection", ["roulette", "uniform"])
@pytest.mark.parametrize("case", [0, 1])
def test_explore_action_frequencies(selection, case):
    pa, present = (jnp.array(v) for v in CASES[case])
    freq = _frequencies(pa, present, jnp.asarray(True), selection)
    # 4 standard errors of a frequency near 1/3 over N_DRAWS draws is about 0.01
    np.testing.assert_allclose(freq, EXPECTED[selection][case], atol=0.01)


@pytest.mark.parametrize("selection", ["roulette", "uniform"])
def test_exploit_is_greedy_whatever_the_explore_selection(selection):
    pa, present = jnp.array([100.0, 300.0, 0.0, 600.0]), jnp.array([True, True, True, False])
    freq = _frequencies(pa, present, jnp.asarray(False), selection)
    np.testing.assert_array_equal(freq, [0.0, 1.0, 0.0, 0.0])


def test_config_validates_the_readings():
    assert XCSFConfig().explore_selection == "roulette" and XCSFConfig().ga_clock == "all"
    with pytest.raises(ValueError, match=r"explore_selection must be one of \('roulette', 'uni"):
        XCSFConfig(explore_selection="random")
    with pytest.raises(ValueError, match=r"ga_clock must be one of \('all', 'explore'\)"):
        XCSFConfig(ga_clock="exploit")


@pytest.mark.parametrize("clock", ["all", "explore"])
def test_ga_clock_ticks_on_exploit_updates_only_under_all(clock):
    cfg = XCSFConfig(net="mlp", N=10, max_hidden=4, ga_clock=clock)
    env, params = envs.make("gridworld")
    k = xcsf.Kernels(env, params, cfg, probes=False)
    pop = empty(cfg, 2, 4)
    net, rates = random_networks(jax.random.PRNGKey(0), 3, cfg, 2)
    put = lambda a, r: a.at[:3].set(r)  # noqa: E731
    pop = pop.replace(
        net=jax.tree.map(put, pop.net, net),
        rates=put(pop.rates, rates),
        num=put(pop.num, jnp.ones(3, jnp.int32)),
        alive=put(pop.alive, jnp.ones(3, bool)),
        fitness=put(pop.fitness, jnp.full(3, 0.01)),
    )
    in_set = jnp.zeros(pop.capacity, bool).at[:3].set(True)
    x, t = jnp.array([0.5, 0.2]), jnp.float32(7.0)

    def tick(do, explore):
        out = k._reinforce(pop, in_set, x, jnp.float32(0.0), jnp.asarray(do), t, explore, None)
        return float(out[1]) - 7.0

    assert tick(True, jnp.asarray(True)) == 1.0
    assert tick(True, jnp.asarray(False)) == (1.0 if clock == "all" else 0.0)
    assert tick(False, jnp.asarray(True)) == 0.0
