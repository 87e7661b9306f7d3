"""XCSFConfig: the paper's defaults, and a ValueError naming the field for bad values."""

import pickle

import pytest

from jaxlcs.config import XCSFConfig


def test_defaults_are_the_papers():
    c = XCSFConfig()
    assert (c.N, c.beta, c.eps0, c.theta_ga, c.theta_del, c.x0, c.eta, c.gamma) == (
        20000,
        0.2,
        0.005,
        50,
        50,
        1,
        0.2,
        0.95,
    )
    assert (c.snn_a, c.snn_b, c.snn_c, c.snn_c_ini, c.snn_mthresh, c.window) == (
        0.3,
        0.05,
        0,
        0.5,
        1.0,
        5,
    )
    assert c.initial_hidden == 1 and c.high_spikes == 3
    assert c.eps0_abs == 5.0  # SPEC 8.1: relative to the reward 1000
    assert XCSFConfig(eps0_relative=False).eps0_abs == 0.005


@pytest.mark.parametrize(
    "field, value",
    [
        ("net", "rbf"),
        ("N", 0),
        ("N", 10.5),
        ("beta", 0.0),
        ("beta", 1.5),
        ("eta", -0.1),
        ("gamma", 1.1),
        ("nu", 0.0),
        ("window", 0),
        ("high_spikes", 6),
        ("initial_hidden", 17),
        ("max_hidden", 0),
        ("birth_link_p", 1.5),
        ("rate_min", 0.0),
        ("mu_max", 0.0),
        ("mu_max", 1.5),
        ("mutation_distribution", "cauchy"),
        ("mutation_scale", "sigma"),
        ("merge_on", "condition"),
        ("connection_selection", "per_neuron"),
        ("cover_batch", 0),
        ("timeout", 0),
        ("tcs_time_base", "seconds"),
        ("tcs_membranes", "forget"),
        ("tcs_reselection", "majority"),
        ("snn_input", "spikes"),
        ("snn_kernel", "cuda"),
        ("snn_kernel_threads", -1),
        ("eps0", float("nan")),
    ],
)
def test_out_of_range_field_raises_value_error_naming_it(field, value):
    with pytest.raises(ValueError, match=field):
        XCSFConfig(**{field: value})


def test_rate_init_max_is_checked_per_rate():
    with pytest.raises(ValueError, match="rate_init_max"):
        XCSFConfig(rate_init_max=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="omega"):
        XCSFConfig(rate_init_max=(1.0, 1.0, 0.0, 1.0))


def test_config_pickled_before_mu_max_existed_reads_its_default():
    """Checkpoints pickle the XCSFConfig; one written before `mu_max` existed has no such
    attribute and must read SPEC 3.2's ceiling of 1, equal (and hash equal) to a new config."""
    state = dict(vars(XCSFConfig()))
    del state["mu_max"]
    old = object.__new__(XCSFConfig)
    old.__dict__.update(state)
    restored = pickle.loads(pickle.dumps(old))
    assert restored.mu_max == 1.0 and restored == XCSFConfig()
    assert hash(restored) == hash(XCSFConfig())
