"""The Khepera II arena of [P] Sect. 9 as a MuJoCo MJX environment (SPEC 5.5, 9.1)."""

from envs.khepera.env import (
    ACTION_MEANINGS,
    CONTROL_PERIOD,
    FORWARD,
    LEFT,
    RIGHT,
    KheperaBumpInputsEnv,
    KheperaEnv,
    KheperaParams,
    KheperaState,
    action_from_outputs,
    load_model,
)
from envs.khepera.plot import plot_arena

__all__ = [
    "ACTION_MEANINGS",
    "CONTROL_PERIOD",
    "FORWARD",
    "LEFT",
    "RIGHT",
    "KheperaBumpInputsEnv",
    "KheperaEnv",
    "KheperaParams",
    "KheperaState",
    "action_from_outputs",
    "load_model",
    "plot_arena",
]
