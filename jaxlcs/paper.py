"""The numbers Howard, Bull & Lanzi report, in one place: each experiment's as
metric -> {configuration: value, "p": the paper's p-value between its two configurations}.

`NUMBERS[<experiment script name>]` is what the scripts print beside ours and what
`jaxlcs.plots.paper_numbers` and the reports read. Q-learning's are keyed by grid step.
"""

# Table 1 (Sect. 7; means of 10 runs): spiking vs MLP N-XCSF on the grid world.
TABLE1 = {
    "stability": {"mlp": 11453.5, "snn": 8280.5, "p": 0.13},
    "mutation": {"mlp": 0.45, "snn": 0.108, "p": 8.6e-10},
    "neurons": {"mlp": 2.01, "snn": 4.623, "p": 1.5e-4},
    "connectivity": {"mlp": 84.95, "snn": 72.33, "p": 5e-4},
    "macroclassifiers": {"mlp": 11237.3, "snn": 3006.9, "p": 1.08e-6},
}
# Table 2 (Sect. 8.1): spiking vs MLP TCS on the grid world.
TABLE2 = {
    "stability": {"mlp": 5687.5, "snn": 5637.67, "p": 0.57},
    "mutation": {"mlp": 0.43, "snn": 0.25, "p": 1.5e-4},
    "neurons": {"mlp": 2.09, "snn": 2.40, "p": 0.51},
    "connectivity": {"mlp": 83.93, "snn": 86.13, "p": 0.065},
    "macroclassifiers": {"mlp": 18148.1, "snn": 16552.25, "p": 1.5e-3},
}
# Table 3 (Sect. 8.2): spiking TCS at grid steps 0.05 and 0.005.
TABLE3 = {
    "stability": {"step0.05": 5637.5, "step0.005": 1244.13, "p": 2.42e-6},
    "mutation": {"step0.05": 0.25, "step0.005": 0.35, "p": 0.01},
    "neurons": {"step0.05": 2.40, "step0.005": 2.55, "p": 0.15},
    "connectivity": {"step0.05": 86.13, "step0.005": 85.09, "p": 0.36},
    "macroclassifiers": {"step0.05": 16552.25, "step0.005": 18384.13, "p": 0.03},
}
# Sect. 6 and 8.2: tabular Q-learning, by grid step (stability in trials; steps as stated).
QLEARNING = {
    0.05: {"stability": 82.6, "steps": "optimal", "optimum": 18.6},
    0.005: {"stability": None, "steps": "> 400", "optimum": 181.4},
}
# Sect. 8.3 reports curves, not a table: the final structure as read off its Fig. 10.
MOUNTAIN_CAR = {"neurons": {"snn": 1.65}, "connectivity": {"snn": 84.5}}
# Sect. 9: the share of the Khepera population's classifiers recomputed.
KHEPERA = {"recomputed_share": {"snn": 0.68}}

NUMBERS = {
    "grid_nxcsf": TABLE1,
    "grid_tcs": TABLE2,
    "grid_tcs_small_step": TABLE3,
    "grid_qlearning": QLEARNING,
    "mountain_car": MOUNTAIN_CAR,
    "khepera": KHEPERA,
}
