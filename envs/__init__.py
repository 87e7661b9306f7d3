"""JAX environments of [P] behind gymnax's contract: `env, params = envs.make(name)`.

Adding an environment is one `REGISTRY` entry: a name and a zero-argument factory returning the env,
whose `default_params` `make` hands back.
"""

from collections.abc import Callable
from typing import Any

from envs.base import Environment
from envs.gridworld import GridParams, GridState, GridWorld, optimal_steps
from envs.mountain_car import MountainCar, MountainCarParams, MountainCarState


def _khepera() -> Environment:
    # Imported on demand: MuJoCo MJX is heavy to import and only the Khepera env needs it.
    from envs.khepera import KheperaEnv

    return KheperaEnv()


def _khepera_bump_inputs() -> Environment:
    from envs.khepera import KheperaBumpInputsEnv

    return KheperaBumpInputsEnv()


def _khepera_bump_tracked() -> Environment:
    from envs.khepera import KheperaBumpInputsEnv

    return KheperaBumpInputsEnv(show=False)


REGISTRY: dict[str, Callable[[], Environment]] = {
    "gridworld": GridWorld,
    # SPEC 5.3: [P]'s step 0.005; the cap must exceed the 380-move worst case.
    "gridworld-small-step": lambda: GridWorld(GridParams(step=0.005, max_steps=2000)),
    "mountain-car": MountainCar,
    "khepera": _khepera,
    # An ablation, not [P]'s task: the last bump's bumpers among the inputs (KheperaBumpInputsEnv).
    "khepera-bump-inputs": _khepera_bump_inputs,
    # [P]'s task (KheperaEnv's six inputs) whose state also tracks the last bump's bumpers, for
    # diagnostics (`experiments.analysis.khepera_policy`); the same world for the same keys.
    "khepera-bump-tracked": _khepera_bump_tracked,
}


def known() -> tuple[str, ...]:
    """The names `make` accepts, sorted."""
    return tuple(sorted(REGISTRY))


def _factory(name: str) -> Callable[[], Environment]:
    if name not in REGISTRY:
        raise ValueError(f"unknown environment {name!r}; known: {', '.join(known())}")
    return REGISTRY[name]


def make(name: str) -> tuple[Environment, Any]:
    """Host side: `(env, default_params)` for a registered name; the params are validated."""
    env = _factory(name)()
    return env, env.default_params


_SHARED: dict = {}


def shared(name: str) -> Environment:
    """Host side: one env object per registered name and factory, built on first use and reused
    (learners cache their compiled kernels by env object, so runs on a name share them). A
    factory replaced in `REGISTRY` gives a new object, so its runs compile afresh."""
    key = (name, _factory(name))
    if key not in _SHARED:
        _SHARED[key] = key[1]()
    return _SHARED[key]


__all__ = [
    "REGISTRY",
    "Environment",
    "GridParams",
    "GridState",
    "GridWorld",
    "MountainCar",
    "MountainCarParams",
    "MountainCarState",
    "known",
    "make",
    "shared",
    "optimal_steps",
]
