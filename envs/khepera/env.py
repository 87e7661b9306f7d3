"""The Khepera II light-seeking task of [P] Sect. 9 as an MJX world (SPEC 5.5, 9.1).

A two-wheeled Khepera II in the walled arena [-1, 1]^2 with a 0.8 m box in the middle must reach
x + y > 1.6, near a 15 W bulb at (1, 1, 1), from a start with x + y < -1.5 (the box in the way).
Physics is MuJoCo MJX (`arena.xml`); sensors are JAX (`sensors.py`).

Actions (SPEC 2.6): 0 forward (both wheels v_max), 1 right (right wheel halved), 2 left (left wheel
halved). The heading persists between actions. One action = one control period
(`params.control_period`, 64 ms by default, SPEC 5.5 [A]), run as MJX steps of 64 ms / `substeps`
(8 ms by default); a longer period is a whole number of the same physics steps, so it changes how
often the learner decides, not the physics. Every count in control periods (trial cap, reverse
cap, the learner's TCS timeout and t_i) counts periods of the chosen length.

Wheel slip (SPEC 5.5 [A]): each action draws per-wheel factors 1 + N(0, slip_sigma) that scale the
commanded wheel speeds for that whole action (and its reverse, if any).

Bumpers (SPEC 5.5, [P]): a bumper contact (read from MJX's contact list at the start of each
substep, so at most one 8 ms substep late) interrupts the action at once; both wheels then turn
backwards at v_max until the robot has moved `reverse_distance` (0.10 m) from where it bumped, or
for at most `reverse_max_steps` control periods (a wall behind it); `reverse_turn` < 1, an
ablation, slows the wheel on the fired bumper's side so the reverse turns the robot away from
it. The whole reverse happens
inside the one `step` call, which then reports `info["bump"] = True` (the learner ends its action
set and forms a new [M]) and counts every control period it spent, reverse included, in
`info["steps"]`.
Under `vmap` the batch runs in lockstep, so a reverse in one world makes that call cost a reverse
for all (the other worlds' results are unaffected).

Observation: float32 [6] = (IR 0, IR 2, IR 5, light 0, light 2, light 5), each in [0, 1] with noise
([P]: the sensors at positions 0, 2, 5). `info` carries all 18 readings: "ir" [8], "light" [8],
"bumpers" bool [2]; plus "bump" bool [], "pose" [3] (x, y, yaw), "periods" int32 [] (control periods
this call took), "steps" int32 [] (this trial's total), "goal" and "truncated" bool [].

Device side: `reset`, `step`, `state_at`, `observe`. Host side: construction, `validate`.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from envs.base import Environment, Info, check_param
from envs.khepera import sensors

ARENA_XML = Path(__file__).with_name("arena.xml")
CONTROL_PERIOD = 0.064  # s, Webots' Khepera examples (SPEC 5.5 [A])
#: 8 ms physics steps: 16 ms bounces off the walls, 4 ms gives the same contacts at twice the cost.
DEFAULT_SUBSTEPS = 8
MAX_CONTROL_PERIOD = 1.024  # s, 16 default periods
MIN_SUBSTEPS, MAX_SUBSTEPS = 8, 64
ROBOT_RADIUS = 0.035  # m, SPEC 5.5
ARENA_HALF = 1.0  # m, walls at x, y = +-1
BOX_HALF = 0.4  # m, box corners at (+-0.4, +-0.4)
#: Starts keep this clearance from the walls: the body radius plus 15 mm [A].
START_MARGIN = 0.05

FORWARD, RIGHT, LEFT = 0, 1, 2
ACTION_MEANINGS = ("forward", "right (right wheel halved)", "left (left wheel halved)")

_ACT, _REVERSE, _DONE = 0, 1, 2  # phases of one step's physics loop


def action_from_outputs(high1: jax.Array, high2: jax.Array) -> jax.Array:
    """Device side: SPEC 2.6's Khepera decoding of a classifier's two output bits -> int32 action.

    (H, H) and (L, L) -> forward, (H, L) -> right, (L, H) -> left.
    """
    return jnp.where(high1 & ~high2, RIGHT, jnp.where(~high1 & high2, LEFT, FORWARD)).astype(
        jnp.int32
    )


@struct.dataclass
class KheperaParams:
    """Khepera knobs, all vmappable leaves; defaults are SPEC 5.5.

    - v_max: wheel speed, rad/s, > 0 ([WB] 10 rad/s = 0.075 m/s at radius 0.0075 m).
    - turn_factor: the slow wheel's share of v_max in a turn, [0, 1] ([P]: halved).
    - slip_sigma: per-action wheel slip, speed x (1 + N(0, slip_sigma)), in [0, 1).
    - ir_noise, light_noise: relative Gaussian sensor noise, >= 0 ([P] 5%, [WB] 10%).
    - ir_red_factor: Webots' IR distance divisor f for the walls' colour, (0, 1] (0.2: not red).
    - light_power: bulb power P in W, > 0 (15 W); light_pos: its (x, y, z) in m, (1, 1, 1).
    - start_sum: starts satisfy x + y < start_sum, in (-1.9, -0.9] (keeps starts clear of walls
      and box); goal_sum: x + y > goal_sum ends the trial, in (start_sum, 1.9).
    - reward: paid at the goal (1000).
    - max_steps: trial cap in control periods, >= 1 (SPEC 5.5 [A]: 10000).
    - control_period: s per action, in (0, 1.024] and a whole multiple of the physics timestep
      (64 ms / substeps; checked by `KheperaEnv.validate_params`) (SPEC 5.5 [A]: 0.064, Webots'
      Khepera examples).
    - reverse_distance: how far a bump backs the robot off, m, in (0, 0.5] (0.10).
    - reverse_max_steps: cap on a reverse in control periods, >= 1 (40, about twice the 21 a free
      0.10 m reverse takes).
    - reverse_turn: the share of v_max the wheel on the side of the bumper that fired reverses
      at, in (0, 1] (1.0: straight back, [P]'s "reverse 10cm"). Below 1 the reverse turns the
      robot away from that bumper (an ablation, not the paper's robot); when both fired it goes
      straight back.
    - bumper_half_width: degrees each bumper covers either side of its mount at +-45 deg, in
      (0, 90] (SPEC 5.5 [A]: 45, so the two cover the front half; the paper gives no width).
    """

    v_max: float = 10.0
    turn_factor: float = 0.5
    slip_sigma: float = 0.05
    ir_noise: float = 0.05
    light_noise: float = 0.10
    ir_red_factor: float = 0.2
    light_power: float = 15.0
    light_pos: tuple[float, float, float] = (1.0, 1.0, 1.0)
    start_sum: float = -1.5
    goal_sum: float = 1.6
    reward: float = 1000.0
    max_steps: int = 10000
    control_period: float = CONTROL_PERIOD
    reverse_distance: float = 0.10
    reverse_max_steps: int = 40
    reverse_turn: float = 1.0
    bumper_half_width: float = sensors.BUMPER_HALF_WIDTH_DEG

    def validate(self) -> None:
        """Host side: raise ValueError naming the first bad field (concrete values only)."""
        check_param("v_max", self.v_max, lambda v: v > 0, "(0, inf)")
        check_param("turn_factor", self.turn_factor, lambda v: (v >= 0) & (v <= 1), "[0, 1]")
        check_param("slip_sigma", self.slip_sigma, lambda v: (v >= 0) & (v < 1), "[0, 1)")
        check_param("ir_noise", self.ir_noise, lambda v: v >= 0, "[0, inf)")
        check_param("light_noise", self.light_noise, lambda v: v >= 0, "[0, inf)")
        check_param("ir_red_factor", self.ir_red_factor, lambda v: (v > 0) & (v <= 1), "(0, 1]")
        check_param("light_power", self.light_power, lambda v: v > 0, "(0, inf)")
        # (x, y, z), or three batches of them before a vmap.
        check_param(
            "light_pos",
            self.light_pos,
            lambda v: (v.shape[:1] == (3,)) & np.all(np.isfinite(v)),
            "R^3 (x, y, z)",
        )
        lowest = 2 * (START_MARGIN - ARENA_HALF)
        highest = -2 * (BOX_HALF + START_MARGIN)
        check_param(
            "start_sum",
            self.start_sum,
            lambda v: (v > lowest) & (v <= highest),
            f"({lowest:g}, {highest:g}]",
        )
        check_param(
            "goal_sum",
            self.goal_sum,
            lambda v, start_sum: (v > start_sum) & (v < -lowest),
            f"(start_sum, {-lowest:g})",
            start_sum=self.start_sum,
        )
        check_param("max_steps", self.max_steps, lambda v: v >= 1, "[1, inf)")
        check_param(
            "control_period",
            self.control_period,
            lambda v: (v > 0) & (v <= MAX_CONTROL_PERIOD),
            f"(0, {MAX_CONTROL_PERIOD:g}] s",
        )
        check_param(
            "reverse_distance",
            self.reverse_distance,
            lambda v: (v > 0) & (v <= 0.5),
            "(0, 0.5]",
        )
        check_param("reverse_max_steps", self.reverse_max_steps, lambda v: v >= 1, "[1, inf)")
        check_param("reverse_turn", self.reverse_turn, lambda v: (v > 0) & (v <= 1), "(0, 1]")
        check_param(
            "bumper_half_width",
            self.bumper_half_width,
            lambda v: (v > 0) & (v <= 90),
            "(0, 90] degrees",
        )


@struct.dataclass
class KheperaState:
    """One robot's trial. data: the MJX world; steps: int32 [], control periods this trial."""

    data: mjx.Data
    steps: jax.Array


def load_model(substeps: int = DEFAULT_SUBSTEPS) -> mujoco.MjModel:
    """Host side: the arena MJCF with timestep = 64 ms / substeps."""
    if not isinstance(substeps, int) or not MIN_SUBSTEPS <= substeps <= MAX_SUBSTEPS:
        raise ValueError(
            f"substeps must be an int in [{MIN_SUBSTEPS}, {MAX_SUBSTEPS}], got {substeps!r}"
        )
    model = mujoco.MjModel.from_xml_path(str(ARENA_XML))
    model.opt.timestep = CONTROL_PERIOD / substeps
    return model


class KheperaEnv(Environment[KheperaState, KheperaParams]):
    """The Khepera arena (module docstring). `substeps` physics steps per 64 ms (static)."""

    def __init__(
        self, default_params: KheperaParams | None = None, substeps: int = DEFAULT_SUBSTEPS
    ) -> None:
        super().__init__(KheperaParams() if default_params is None else default_params)
        self.substeps = substeps
        self.mj_model = load_model(substeps)
        self.model = mjx.put_model(self.mj_model)
        self._chassis = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "chassis")
        self._robot = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, "robot")
        # A C forward pass places the static walls and box once; `state_at` only moves the robot
        # (every mjx.step recomputes the rest, and the IR rays see only the static geoms).
        data = mujoco.MjData(self.mj_model)
        mujoco.mj_forward(self.mj_model, data)
        self._template = mjx.put_data(self.mj_model, data)

    # SPEC 2.6: output codes (H,H), (H,L), (L,H), (L,L) -> forward, right, left, forward [A]
    action_decoding = (0, 1, 2, 0)

    @property
    def num_actions(self) -> int:
        return 3

    def validate_params(self, params: KheperaParams) -> None:
        """Host side: `KheperaParams.validate`, and the control period a whole number of physics
        steps (64 ms / substeps each)."""
        super().validate_params(params)
        dt = float(self.mj_model.opt.timestep)
        check_param(
            "control_period",
            params.control_period,
            lambda v: np.abs(v / dt - np.round(v / dt)) < 1e-4,
            f"whole multiples of the physics timestep {dt:g} s (64 ms / substeps {self.substeps})",
        )

    @property
    def obs_size(self) -> int:
        return 2 * len(sensors.INPUT_SENSORS)

    def state_at(self, pose: jax.Array) -> KheperaState:
        """Device side: a fresh trial (at rest, steps 0) with the robot at pose [3] (x, y, yaw)."""
        pose = jnp.asarray(pose, jnp.float32)
        half = pose[2] / 2
        qpos = self._template.qpos.at[:7].set(
            jnp.stack([pose[0], pose[1], 0.0, jnp.cos(half), 0.0, 0.0, jnp.sin(half)])
        )
        data = self._template.replace(
            qpos=qpos,
            qvel=jnp.zeros_like(self._template.qvel),
            qacc_warmstart=jnp.zeros_like(self._template.qacc_warmstart),
            ctrl=jnp.zeros_like(self._template.ctrl),
        )
        return KheperaState(data=data, steps=jnp.zeros((), jnp.int32))

    def observe(
        self, key: jax.Array, state: KheperaState, params: KheperaParams
    ) -> tuple[jax.Array, Info]:
        """Device side: (obs [6], readings) with readings "ir" [8], "light" [8], "pose" [3]."""
        key_ir, key_light = jax.random.split(key)
        data = state.data
        pose = sensors.pose_of(data.qpos)
        ir = sensors.ir_response(sensors.ir_distances(self.model, data, pose), params.ir_red_factor)
        ir = sensors.with_noise(key_ir, ir, params.ir_noise)
        light = sensors.light_response(pose, jnp.asarray(params.light_pos), params.light_power)
        light = sensors.with_noise(key_light, light, params.light_noise)
        idx = jnp.asarray(sensors.INPUT_SENSORS)
        obs = jnp.concatenate([ir[idx], light[idx]])
        return obs, {"ir": ir, "light": light, "pose": pose}

    def reset_env(self, key: jax.Array, params: KheperaParams) -> tuple[jax.Array, KheperaState]:
        # Uniform over the start triangle x, y >= lo, x + y < start_sum (SPEC 5.5 [A]): fold the
        # unit square onto its lower-left half.
        key_xy, key_yaw, key_obs = jax.random.split(key, 3)
        u = jax.random.uniform(key_xy, (2,))
        u = jnp.where(u.sum() > 1, 1 - u, u)
        lo = START_MARGIN - ARENA_HALF
        xy = lo + (params.start_sum - 2 * lo) * u
        heading = jax.random.uniform(key_yaw, (), minval=-jnp.pi, maxval=jnp.pi)
        state = self.state_at(jnp.concatenate([xy, heading[None]]))
        obs, _ = self.observe(key_obs, state, params)
        return obs, state

    def step_env(
        self, key: jax.Array, state: KheperaState, action: jax.Array, params: KheperaParams
    ) -> tuple[jax.Array, KheperaState, jax.Array, jax.Array, Info]:
        key_slip, key_obs = jax.random.split(key)
        slip = 1.0 + params.slip_sigma * jax.random.normal(key_slip, (2,))
        slow = jnp.asarray(params.turn_factor, jnp.float32)
        one = jnp.ones((), jnp.float32)
        # (left, right) wheel shares; SPEC 2.6: right = right wheel halved, left = left halved.
        share = jnp.where(
            action == RIGHT,
            jnp.stack([one, slow]),
            jnp.where(action == LEFT, jnp.stack([slow, one]), jnp.stack([one, one])),
        )
        drive = params.v_max * share * slip
        turn = jnp.asarray(params.reverse_turn, jnp.float32)
        # Physics steps per control period (the params passed validate_params: a whole number).
        n = jnp.round(params.control_period / self.mj_model.opt.timestep).astype(jnp.int32)
        reverse_cap = params.reverse_max_steps * n

        def running(carry: tuple) -> jax.Array:
            return carry[2] != _DONE

        def substep(carry: tuple) -> tuple:
            data, k, phase, bumpers, bump_xy, bump_k = carry
            # The reverse slows the wheel on the fired bumper's side (B1 front-left: the left
            # wheel), which turns the robot's front away from it; both or neither: straight.
            left, right = bumpers[0] & ~bumpers[1], bumpers[1] & ~bumpers[0]
            back_share = jnp.stack([jnp.where(left, turn, one), jnp.where(right, turn, one)])
            back = -params.v_max * back_share * slip
            data = data.replace(ctrl=jnp.where(phase == _REVERSE, back, drive))
            data = mjx.step(self.model, data)
            k = k + 1
            hits = sensors.bumper_hits(
                data, self._chassis, self._robot, params.bumper_half_width
            ) & (phase == _ACT)
            bump = jnp.any(hits)
            bumpers = bumpers | hits
            bump_xy = jnp.where(bump, data.qpos[:2], bump_xy)
            bump_k = jnp.where(bump, k, bump_k)
            backed_off = jnp.linalg.norm(data.qpos[:2] - bump_xy) >= params.reverse_distance
            phase = jnp.where(
                phase == _ACT,
                jnp.where(bump, _REVERSE, jnp.where(k >= n, _DONE, _ACT)),
                jnp.where(backed_off | (k - bump_k >= reverse_cap), _DONE, phase),
            )
            return data, k, phase, bumpers, bump_xy, bump_k

        zero = jnp.zeros((), jnp.int32)
        carry = (state.data, zero, zero + _ACT, jnp.zeros(2, bool), state.data.qpos[:2], zero)
        data, k, _, bumpers, _, _ = jax.lax.while_loop(running, substep, carry)

        periods = (k + n - 1) // n
        steps = state.steps + periods
        new_state = KheperaState(data=data, steps=steps)
        obs, readings = self.observe(key_obs, new_state, params)
        pose = readings["pose"]
        goal = pose[0] + pose[1] > params.goal_sum
        truncated = (steps >= params.max_steps) & ~goal
        reward = jnp.where(goal, params.reward, 0.0)
        info = {
            **readings,
            "bumpers": bumpers,
            "bump": jnp.any(bumpers),
            "periods": periods,
            "steps": steps,
            "goal": goal,
            "truncated": truncated,
        }
        return obs, new_state, reward, goal | truncated, info


#: `KheperaBumpInputsEnv`: observations a bump's side stays in the inputs, the fired one's
#: included (the bump-turn reference policy's 10-action turn).
BUMP_HOLD = 10


@struct.dataclass
class KheperaBumpState(KheperaState):
    """A `KheperaState` that also remembers the last bump: hold, int32 [], observations its side
    stays in the inputs; side, float32 [2], the bumpers that fired (B1 front-left, B2
    front-right)."""

    hold: jax.Array
    side: jax.Array


class KheperaBumpInputsEnv(KheperaEnv):
    """An ablation, not the paper's task: the Khepera arena with the bumpers among the inputs.

    The observation is the six inputs of `KheperaEnv` followed by the two bumpers that fired in
    the last bump (1.0 each, else 0.0), shown from the observation the bump's step returns, where
    a TCS learner forms its next [M], for `hold` observations, then zeros until the next bump.
    [P]'s learner has no such inputs: after the 10 cm reverse its six inputs do not tell which
    bumper fired (docs/findings.md, "What drives the Khepera robot"), and a turn after a bump
    helps only away from it (`experiments.khepera.reference_report`'s bump-turn policies).
    Running the learner on this env asks whether it can learn to answer bumps once it can tell
    their side. Physics, the first six inputs and every `info` field are `KheperaEnv`'s for the
    same keys.

    With `show=False` the bumpers stay out of the observation (the plain env's six inputs) and
    only the state tracks them: the same task as `KheperaEnv`, for diagnostics that need to know
    which bumper fired (`experiments.analysis.khepera_policy` replays plain runs on it)."""

    def __init__(
        self,
        default_params: KheperaParams | None = None,
        substeps: int = DEFAULT_SUBSTEPS,
        hold: int = BUMP_HOLD,
        show: bool = True,
    ) -> None:
        if not isinstance(hold, int) or hold < 1:
            raise ValueError(f"hold must be an int >= 1 (observations), got {hold!r}")
        if not isinstance(show, bool):
            raise ValueError(f"show must be True or False, got {show!r}")
        super().__init__(default_params, substeps)
        self.hold = hold
        self.show = show

    @property
    def obs_size(self) -> int:
        return super().obs_size + 2 * self.show

    def _inputs(self, obs: jax.Array, state: KheperaBumpState) -> jax.Array:
        """The six inputs and, when shown, the last bump's bumpers while held, zeros after."""
        if not self.show:
            return obs
        return jnp.concatenate([obs, jnp.where(state.hold > 0, state.side, 0.0)])

    def state_at(self, pose: jax.Array) -> KheperaBumpState:
        base = super().state_at(pose)
        return KheperaBumpState(
            data=base.data, steps=base.steps, hold=jnp.zeros((), jnp.int32), side=jnp.zeros(2)
        )

    def reset_env(self, key, params):
        obs, state = super().reset_env(key, params)  # its state comes from `state_at`: no bump
        return self._inputs(obs, state), state

    def step_env(self, key, state, action, params):
        obs, base, reward, done, info = super().step_env(key, state, action, params)
        bump = info["bump"]
        state = KheperaBumpState(
            data=base.data,
            steps=base.steps,
            hold=jnp.where(bump, self.hold, jnp.maximum(state.hold - 1, 0)).astype(jnp.int32),
            side=jnp.where(bump, info["bumpers"].astype(jnp.float32), state.side),
        )
        return self._inputs(obs, state), state, reward, done, info
