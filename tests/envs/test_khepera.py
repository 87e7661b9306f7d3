"""Khepera arena (SPEC 5.5, 9.1): physical properties of the MJX world and its sensors.

Expected values come from the SPEC's numbers and plain geometry written here (wheel radius x speed,
the wall planes, the SPEC's sensor poses and lookup tables), never from the env's own functions.
MJX compiles are slow on CPU, so every test shares four jitted functions with fixed batch shapes:
a batch of B worlds for `step`, N placements for `observe`, N keys for `reset`.
"""

import pickle

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.khepera import (
    ACTION_MEANINGS,
    FORWARD,
    LEFT,
    RIGHT,
    KheperaBumpInputsEnv,
    KheperaEnv,
    KheperaParams,
    action_from_outputs,
    plot_arena,
)

B, N = 4, 64
ENV = KheperaEnv()
PARAMS = ENV.default_params
EXACT = PARAMS.replace(slip_sigma=0.0, ir_noise=0.0, light_noise=0.0)

STEP = jax.jit(jax.vmap(ENV.step, in_axes=(0, 0, 0, None)))
PLACE = jax.jit(jax.vmap(ENV.state_at))
OBSERVE = jax.jit(jax.vmap(ENV.observe, in_axes=(0, 0, None)))
RESET = jax.jit(jax.vmap(ENV.reset, in_axes=(0, None)))
PLACE_N = jax.jit(jax.vmap(ENV.state_at))  # its own jit: N placements, PLACE has B

PERIOD = 0.064  # s, SPEC 5.5
V = 10.0 * 0.0075  # m/s: v_max x wheel radius (SPEC 5.5)
TRACK = 2 * 0.026  # m between the wheels
RADIUS = 0.035  # body
IR_REACH = 0.05 * 0.2  # m: lookup range x Webots' red factor for non-red walls (SPEC 5.5)
# SPEC 5.5's poses (forward, left, heading ccw from forward) of the sensors at positions 0, 2, 5.
SPEC_POSES = {0: (0.015, 0.027, 63.0), 2: (0.029, 0.007, 0.0), 5: (0.015, -0.027, -68.5)}


def drive(poses, actions, params=EXACT, seed=0):
    """Step B worlds from poses [B, 3] through actions [T, B]; returns per-step numpy arrays.

    Keys: pose [T, B, 3], reward, done, and every info field, each with a leading T axis.
    """
    state = PLACE(jnp.asarray(poses, jnp.float32))
    keys = jax.random.split(jax.random.PRNGKey(seed), (len(actions), B))
    out = []
    for key, action in zip(keys, jnp.asarray(actions, jnp.int32), strict=True):
        _, state, reward, done, info = STEP(key, state, action, params)
        out.append({**info, "reward": reward, "done": done})
    return {k: np.stack([np.asarray(o[k]) for o in out]) for k in out[0]}


def observe_at(poses, params=EXACT, seed=0):
    """obs [N, 6] and readings for N placements [N, 3] (padded by repeating the last pose)."""
    poses = np.asarray(poses, np.float32)
    padded = np.concatenate([poses, np.repeat(poses[-1:], N - len(poses), axis=0)])
    keys = jax.random.split(jax.random.PRNGKey(seed), N)
    obs, readings = OBSERVE(keys, PLACE_N(padded), params)
    return np.asarray(obs)[: len(poses)], {
        k: np.asarray(v)[: len(poses)] for k, v in readings.items()
    }


def unwrap_yaw(pose):
    return np.unwrap(pose[..., 2], axis=0)


def wrap(angle):
    return np.angle(np.exp(1j * np.asarray(angle)))


@pytest.mark.slow
def test_straight_drive_at_wheel_speed_with_heading_kept():
    headings = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
    poses = np.array([[-0.7, -0.7, 0], [0.7, -0.7, 0], [0.7, 0.7, 0], [-0.7, 0.7, 0]])
    poses[:, 2] = headings
    run = drive(poses, np.full((30, B), FORWARD))
    pose = run["pose"]
    # Skip 3 periods of spin-up; then v = v_max x r.
    disp = pose[-1, :, :2] - pose[2, :, :2]
    speed = np.linalg.norm(disp, axis=1) / (27 * PERIOD)
    np.testing.assert_allclose(speed, V, rtol=0.02)
    direction = np.arctan2(disp[:, 1], disp[:, 0])
    np.testing.assert_allclose(wrap(direction - headings), 0, atol=1e-2)
    np.testing.assert_allclose(wrap(pose[-1, :, 2] - headings), 0, atol=1e-2)
    # In open space (>= 0.2 m from anything) no IR sees anything and nothing bumps.
    assert np.all(run["ir"] == 0) and not run["bump"].any()
    np.testing.assert_array_equal(run["steps"][:, 0], np.arange(1, 31))


def test_slip_perturbs_wheel_speeds_per_action():
    poses = np.tile([-0.7, -0.7, 0.0], (B, 1))
    exact = drive(poses, np.full((30, B), FORWARD))
    slipping = drive(poses, np.full((30, B), FORWARD), params=PARAMS.replace(ir_noise=0.0))
    # Without slip, identical worlds stay identical; with it, headings random-walk apart by
    # about sqrt(30) x 0.05 sqrt(2) V / TRACK x PERIOD = 2 deg.
    assert np.ptp(exact["pose"][-1], axis=0).max() < 1e-6
    spread = np.degrees(np.std(unwrap_yaw(slipping["pose"])[-1]))
    assert 0.2 < spread < 10


@pytest.mark.slow
@pytest.mark.parametrize("turn, sign", [(RIGHT, -1), (LEFT, +1)])
def test_halving_one_wheel_turns_that_way(turn, sign):
    poses = np.array([[-0.7, -0.7, 0.0], [0.7, -0.7, 1.0], [0.7, 0.6, 2.0], [-0.7, 0.6, -2.0]])
    run = drive(poses, np.full((20, B), turn))
    yaw = unwrap_yaw(run["pose"])
    rate = (yaw[-1] - yaw[2]) / (17 * PERIOD)
    # Differential drive: omega = (v_right - v_left) / track, wheel speeds V and V / 2.
    np.testing.assert_allclose(rate, sign * (V / 2) / TRACK, rtol=0.05)
    path = np.linalg.norm(np.diff(run["pose"][2:, :, :2], axis=0), axis=2).sum(axis=0)
    np.testing.assert_allclose(path / (17 * PERIOD), 0.75 * V, rtol=0.05)


def test_walls_and_box_stop_the_robot():
    poses = np.array(
        [
            [0.7, 0.0, 0.5],  # east wall at 29 deg off normal
            [0.0, 0.7, np.pi / 2],  # north wall head-on
            [-0.7, 0.0, 0.0],  # the box's west face head-on
            [-0.7, -0.7, np.pi / 4],  # the box's corner
        ]
    )
    run = drive(poses, np.full((120, B), FORWARD))
    x, y = run["pose"][..., 0], run["pose"][..., 1]
    # 2 mm is the soft contact's allowance.
    assert np.all(np.abs(x) <= 1 - RADIUS + 2e-3) and np.all(np.abs(y) <= 1 - RADIUS + 2e-3)
    outside = np.maximum(np.abs(np.stack([x, y])) - 0.4, 0)  # per axis, beyond the box's faces
    assert np.all(np.hypot(*outside) >= RADIUS - 2e-3)  # body centre to box >= body radius
    assert run["bump"].any(axis=0).all()  # each one did reach its obstacle


def test_bump_on_contact_then_reverse_10_cm():
    headings = np.radians([0.0, 30.0, -30.0, 180.0])
    poses = np.array([[0.9, 0.0, 0], [0.9, 0.2, 0], [0.9, -0.2, 0], [0.5, 0.6, 0]])
    poses[:, 2] = headings
    run = drive(poses, np.full((20, B), FORWARD))
    for w in range(3):
        (calls,) = np.nonzero(run["bump"][:, w])
        first = calls[0]
        before = run["pose"][first - 1, w]
        gap = (1 - RADIUS) - before[0]  # body to east wall, along x
        # It bumps in the first period that reaches the wall: contacts are read at the start of
        # each 8 ms substep, so a touch in a period's last substep (gap ~0 or the soft contact's
        # 0.5 mm) fires at the start of the next period.
        assert -1e-3 < gap <= V * PERIOD * np.cos(headings[w]) + 1e-3
        assert not run["bump"][:first, w].any()
        # Contact point = where the body meets the wall; the reverse backs 0.10 m from there.
        contact = before[:2] + gap / np.cos(headings[w]) * np.array(
            [np.cos(headings[w]), np.sin(headings[w])]
        )
        backed = np.linalg.norm(run["pose"][first, w, :2] - contact)
        assert 0.095 <= backed <= 0.11
        # The reverse counts: 0.10 m at V takes about 21 periods.
        assert 19 <= run["steps"][first, w] - run["steps"][first - 1, w] <= 24
    # The wall is at bearing -30 deg for heading +30 deg: front-right (B2); and vice versa.
    first = np.argmax(run["bump"], axis=0)
    assert run["bumpers"][first[1], 1].tolist() == [False, True]
    assert run["bumpers"][first[2], 2].tolist() == [True, False]
    assert not run["bump"][:, 3].any()


def test_bump_inputs_show_the_last_bumps_side_for_hold_observations():
    """The ablation env (`KheperaBumpInputsEnv`, hold 3 here): the same world and six inputs as
    the plain env for the same keys, then the bumpers that fired in the last bump, from the
    observation its step returns for `hold` observations; zeros otherwise."""
    hold = 3
    env = KheperaBumpInputsEnv(hold=hold)
    assert env.obs_size == ENV.obs_size + 2 == 8
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    # Headings +-30 deg into the east wall: B2 (front-right), then B1 (front-left); one in the
    # open, which never bumps.
    poses = np.array([[0.93, 0.2, np.radians(30)], [0.93, -0.2, np.radians(-30)],
                      [0.0, 0.6, 0.0], [0.0, -0.6, np.pi]], np.float32)  # fmt: skip
    plain, bump = PLACE(jnp.asarray(poses)), jax.jit(jax.vmap(env.state_at))(jnp.asarray(poses))
    keys = jax.random.split(jax.random.PRNGKey(0), (16, B))
    action = jnp.full(B, FORWARD, jnp.int32)
    rows = []
    for key in keys:
        obs6, plain, _, _, info = STEP(key, plain, action, PARAMS)
        obs8, bump, _, _, _ = step(key, bump, action, PARAMS)
        np.testing.assert_array_equal(obs8[:, :6], obs6)  # noise and slip as the plain env's
        rows.append(
            (np.asarray(obs8[:, 6:]), np.asarray(info["bumpers"]), np.asarray(info["bump"]))
        )
    memory, bumpers, bumped = (np.stack(r) for r in zip(*rows, strict=True))
    for w, fired in ((0, [0.0, 1.0]), (1, [1.0, 0.0])):
        (calls,) = np.nonzero(bumped[:, w])
        first = calls[0]
        assert len(calls) == 1 and bumpers[first, w].astype(float).tolist() == fired
        assert 0 < first < len(keys) - hold  # observations before and after the memory
        np.testing.assert_array_equal(memory[:first, w], 0.0)
        np.testing.assert_array_equal(memory[first : first + hold, w], [fired] * hold)
        np.testing.assert_array_equal(memory[first + hold :, w], 0.0)
    assert not bumped[:, 2:].any() and not memory[:, 2:].any()
    # show=False ("khepera-bump-tracked"): the same state updates, the plain env's six inputs.
    tracked = KheperaBumpInputsEnv(hold=hold, show=False)
    assert tracked.obs_size == ENV.obs_size == 6
    np.testing.assert_array_equal(tracked._inputs(obs6, bump), obs6)
    assert np.asarray(bump.side).tolist() == [[0, 1], [1, 0], [0, 0], [0, 0]]
    with pytest.raises(ValueError, match="hold must be an int >= 1"):
        KheperaBumpInputsEnv(hold=0)
    with pytest.raises(ValueError, match="show must be True or False"):
        KheperaBumpInputsEnv(show=1)


def test_narrower_bumpers_miss_a_head_on_wall():
    """bumper_half_width (SPEC 5.5 [A]): at 20 deg either side of the +-45 deg mounts, a wall met
    head-on (bearing 0, 45 deg from each mount) fires neither bumper, so the robot stays pressed
    to it; met at +-30 deg heading (bearing -+30, 15 deg from a mount) it fires that one."""
    headings = np.radians([0.0, 30.0, -30.0, 180.0])
    poses = np.array([[0.9, 0.0, 0], [0.9, 0.2, 0], [0.9, -0.2, 0], [0.5, 0.6, 0]])
    poses[:, 2] = headings
    run = drive(poses, np.full((20, B), FORWARD), EXACT.replace(bumper_half_width=20.0))
    assert not run["bump"][:, 0].any()
    assert run["pose"][-1, 0, 0] == pytest.approx(1 - RADIUS, abs=2e-3)  # at the wall, not backed
    first = np.argmax(run["bump"], axis=0)
    assert run["bump"][:, 1].any() and run["bump"][:, 2].any()
    assert run["bumpers"][first[1], 1].tolist() == [False, True]
    assert run["bumpers"][first[2], 2].tolist() == [True, False]


def test_reverse_turn_turns_the_robot_away_from_the_bumper_that_fired():
    """reverse_turn (an ablation): the wheel on the fired bumper's side reverses at that share of
    v_max. At 0.5 the wheels run -V and -V/2, an arc of radius 0.75 V / (V / (2 TRACK)) =
    1.5 TRACK, and the reverse ends when the robot is 0.10 m (a chord) from the bump: a turn of
    2 asin(0.10 / (2 x 1.5 TRACK)) = 80 deg, front away from the wall (B2 fired: ccw)."""
    poses = np.array([[0.9, 0.2, np.radians(30)], [0.9, -0.2, np.radians(-30)],
                      [0.5, 0.6, np.pi], [0.5, -0.6, np.pi]])  # fmt: skip
    run = drive(poses, np.full((20, B), FORWARD), EXACT.replace(reverse_turn=0.5))
    turn = np.degrees(2 * np.arcsin(0.10 / (2 * 1.5 * TRACK)))
    for w, fired, sign in ((0, [False, True], +1), (1, [True, False], -1)):
        (calls,) = np.nonzero(run["bump"][:, w])
        first = calls[0]
        assert run["bumpers"][first, w].tolist() == fired
        yaw = np.degrees(wrap(run["pose"][first, w, 2] - run["pose"][first - 1, w, 2]))
        # 5%: the wheels' spin-up into the reverse, which the arc does not have.
        assert yaw == pytest.approx(sign * turn, rel=0.05)
        contact_x = 1 - RADIUS  # the body touches the east wall; y moves on the arc
        assert run["pose"][first, w, 0] < contact_x - 0.03  # it did back off the wall
    assert not run["bump"][:, 2:].any()  # in the open, reverse_turn changes nothing
    straight = drive(poses, np.full((20, B), FORWARD))
    np.testing.assert_array_equal(run["pose"][:, 2:], straight["pose"][:, 2:])


@pytest.mark.parametrize("field, default", [("bumper_half_width", 45.0), ("reverse_turn", 1.0)])
def test_params_pickled_before_a_field_existed_read_its_default(field, default):
    """Checkpoints pickle KheperaParams; one written before a field existed has no such
    attribute and must read the default, in a pytree of the same leaves."""
    state = dict(vars(PARAMS))
    del state[field]
    old = object.__new__(KheperaParams)
    old.__dict__.update(state)
    restored = pickle.loads(pickle.dumps(old))
    assert getattr(restored, field) == default and restored == PARAMS
    assert len(jax.tree.leaves(restored)) == len(jax.tree.leaves(PARAMS))


def test_ir_rises_within_range_and_is_zero_beyond():
    # Sensor 2 faces the east wall (heading 0); sensor 0 does at heading -63 deg.
    gaps = np.array([0.03, 0.015, 0.0101, 0.009, 0.008, 0.007, 0.006])
    fwd2, _, _ = SPEC_POSES[2]
    f0, l0, a0 = SPEC_POSES[0]
    h0 = -np.radians(a0)
    x0 = 1 - gaps - (f0 * np.cos(h0) - l0 * np.sin(h0))  # sensor 0 at x = 1 - gap
    poses = np.concatenate(
        [
            np.stack([1 - fwd2 - gaps, np.zeros(7), np.zeros(7)], axis=1),
            np.stack([x0, np.zeros(7), np.full(7, h0)], axis=1),
        ]
    )
    obs, readings = observe_at(poses)
    expected = np.clip(1 - gaps / IR_REACH, 0, 1)  # linear lookup on distance / red factor
    np.testing.assert_allclose(obs[:7, 1], expected, atol=0.02)  # obs[1] = IR 2
    np.testing.assert_allclose(obs[7:, 0], expected, atol=0.03)  # obs[0] = IR 0
    assert np.all(obs[:7, 1][gaps > IR_REACH] == 0)
    assert np.all(np.diff(obs[:7, 1]) >= 0)
    np.testing.assert_array_equal(obs[:, :3], readings["ir"][:, [0, 2, 5]])


def light_reference(pose, sensor):
    """SPEC 5.5's light reading, numpy, from the SPEC pose table and a 15 W bulb at (1, 1, 1)."""
    f, l, a = SPEC_POSES[sensor]
    x, y, h = pose
    origin = np.array([x + f * np.cos(h) - l * np.sin(h), y + f * np.sin(h) + l * np.cos(h), 0.017])
    normal = np.array([np.cos(h + np.radians(a)), np.sin(h + np.radians(a)), 0.0])
    to_light = np.array([1.0, 1.0, 1.0]) - origin
    d2 = to_light @ to_light
    e = 15 * max(0.0, normal @ to_light / np.sqrt(d2)) / (4 * np.pi * d2)
    return np.interp(e, [0, 0.2], [500, 10]) / 500


def test_light_readings_follow_the_bulb():
    # Turning away from the light, the forward sensor (2) darkens until it faces away (1 = dark).
    towards = np.pi / 4  # from (-0.5, -0.5) the light is to the north-east
    headings = towards + np.radians([0, 45, 80, 100, 180])
    poses = np.stack([np.full(5, -0.5), np.full(5, -0.5), headings], axis=1)
    obs, _ = observe_at(poses)
    light2 = obs[:, 4]
    assert np.all(np.diff(light2) >= 0) and light2[0] < 0.1 and light2[-1] == 1.0
    for sensor, column in ((0, 3), (2, 4), (5, 5)):
        ref = [light_reference(p, sensor) for p in poses]
        np.testing.assert_allclose(obs[:, column], ref, atol=0.02)


def test_readings_stay_in_unit_interval_with_noise():
    keys = jax.random.split(jax.random.PRNGKey(3), N)
    obs, _ = RESET(keys, PARAMS)
    assert obs.shape == (N, ENV.obs_size) and np.all((obs >= 0) & (obs <= 1))
    # Two poses, each observed N / 2 times: relative noise ~5% on IR, ~10% on light (SPEC 5.5).
    ir_pose = [1 - 0.029 - 0.007, 0.0, 0.0]  # forward IR 7 mm from the wall: about 0.3
    light_pose = [-0.5, -0.5, np.pi / 4 + np.pi / 3]  # light 60 deg off sensor 2: about 0.5
    poses = np.array([ir_pose] * (N // 2) + [light_pose] * (N // 2), np.float32)
    keys = jax.random.split(jax.random.PRNGKey(4), N)
    state = PLACE_N(poses)
    obs, readings = OBSERVE(keys, state, PARAMS)
    obs_exact, _ = OBSERVE(keys, state, EXACT)
    for column, rows, sigma in ((1, slice(0, N // 2), 0.05), (4, slice(N // 2, N), 0.10)):
        exact = np.asarray(obs_exact[rows, column])
        assert 0.2 < exact.min() < 0.8
        rel = np.asarray(obs[rows, column]) / exact - 1
        assert 0.6 * sigma < rel.std() < 1.5 * sigma
    assert np.all(np.asarray(readings["ir"][:, 6]) == 0)  # the rear sees nothing: zero stays zero
    for k in ("ir", "light"):
        v = np.asarray(readings[k])
        assert v.shape == (N, 8) and np.all((v >= 0) & (v <= 1))


def test_starts_behind_the_box_with_random_heading():
    keys = jax.random.split(jax.random.PRNGKey(5), N)
    _, state = RESET(keys, PARAMS)
    x, y = np.asarray(state.data.qpos[:, 0]), np.asarray(state.data.qpos[:, 1])
    q = np.asarray(state.data.qpos[:, 3:7])
    heading = 2 * np.arctan2(q[:, 3], q[:, 0])
    assert np.all(x + y < -1.5)
    assert np.all((np.abs(x) < 1 - RADIUS) & (np.abs(y) < 1 - RADIUS))
    assert np.ptp(wrap(heading)) > 5  # headings spread over the circle
    assert np.all(np.asarray(state.steps) == 0)


def test_goal_pays_1000_and_the_cap_truncates():
    # Two robots drive north-east over the goal line x + y = 1.6, two stay far from it.
    poses = np.array(
        [[0.76, 0.76, np.pi / 4], [0.72, 0.82, np.pi / 4], [-0.7, -0.7, 0.0], [-0.7, 0.7, 0.0]]
    )
    run = drive(poses, np.full((25, B), FORWARD))
    s = run["pose"][..., 0] + run["pose"][..., 1]
    np.testing.assert_array_equal(run["done"], s > 1.6)
    np.testing.assert_array_equal(run["goal"], s > 1.6)
    np.testing.assert_array_equal(run["reward"], np.where(s > 1.6, 1000.0, 0.0))
    assert run["done"][:, :2].any(axis=0).all() and not run["done"][:, 2:].any()
    assert not run["truncated"].any()
    # A cap of 5 ends every trial at its 5th step, as truncated unless it is in the goal.
    poses[0, :2] = 0.82
    capped = drive(poses, np.full((6, B), FORWARD), params=EXACT.replace(max_steps=5))
    assert capped["goal"][:, 0].all() and not capped["truncated"][:, 0].any()
    assert not capped["done"][:4, 1:].any()
    np.testing.assert_array_equal(capped["truncated"][4], [False, True, True, True])
    np.testing.assert_array_equal(capped["done"][4], [True, True, True, True])


def test_a_world_in_a_batch_equals_it_alone():
    # World 0 bumps (its batch-mates then idle through its reverse); each must be unaffected.
    poses = np.array([[0.94, 0.0, 0.0], [-0.7, -0.7, 0.3], [0.7, 0.6, 2.0], [-0.6, 0.7, -1.0]])
    actions = np.random.default_rng(0).integers(0, 3, (10, B))
    actions[:, 0] = FORWARD
    mixed = drive(poses, actions, params=PARAMS, seed=7)
    assert mixed["bump"][:, 0].any()
    for w in range(B):
        alone = drive(
            np.repeat(poses[w : w + 1], B, 0),
            np.repeat(actions[:, w : w + 1], B, 1),
            params=PARAMS,
            seed=7,
        )
        # Keys differ per lane, so compare with the lane that got world w's keys.
        for k in ("pose", "ir", "light", "steps", "bump"):
            np.testing.assert_allclose(alone[k][:, w], mixed[k][:, w], atol=1e-6)


@pytest.mark.slow
def test_unbatched_step_equals_batched():
    step = jax.jit(ENV.step)
    poses = np.array([[0.9, 0.0, 0.0], [-0.7, -0.7, 0.3], [0.7, 0.6, 2.0], [-0.6, 0.7, -1.0]])
    actions = np.random.default_rng(1).integers(0, 3, (10, B))
    batched = drive(poses, actions, params=PARAMS, seed=9)
    keys = jax.random.split(jax.random.PRNGKey(9), (10, B))
    for w in range(B):
        state = ENV.state_at(jnp.asarray(poses[w], jnp.float32))
        for t in range(10):
            _, state, _, _, info = step(keys[t, w], state, int(actions[t, w]), PARAMS)
            np.testing.assert_allclose(info["pose"], batched["pose"][t, w], atol=1e-5)


def test_no_recompilation_after_warm_up():
    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, _secs, **_: (
            compiles.append(event)
            if event == "/jax/core/compile/backend_compile_duration"
            else None
        )
    )
    poses = jnp.array([[-0.7, -0.7, 0.0]] * B, jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(0), B)
    forward, mixed = jnp.zeros(B, jnp.int32), jnp.array([0, 1, 2, 0], jnp.int32)
    _, state, *_ = STEP(keys, PLACE(poses), forward, PARAMS)  # warm-up
    jax.block_until_ready(state)
    compiles.clear()
    # Fresh and stepped states, every action, other param values: all one compiled step.
    for params in (PARAMS, EXACT, EXACT.replace(max_steps=5, v_max=5.0)):
        _, state, *_ = STEP(keys, PLACE(poses), mixed, params)
        _, state, *_ = STEP(keys, state, forward, params)
    jax.block_until_ready(state)
    assert compiles == [] and STEP._cache_size() == 1


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("v_max", 0.0, "(0, inf)"),
        ("slip_sigma", -0.1, "[0, 1)"),
        ("turn_factor", 1.5, "[0, 1]"),
        ("ir_red_factor", 0.0, "(0, 1]"),
        ("start_sum", -0.5, "(-1.9, -0.9]"),
        ("goal_sum", 1.95, "(start_sum, 1.9)"),
        ("max_steps", 0, "[1, inf)"),
        ("reverse_distance", 0.0, "(0, 0.5]"),
        ("control_period", 0.0, "(0, 1.024] s"),
        ("bumper_half_width", 0.0, "(0, 90] degrees"),
        ("bumper_half_width", 91.0, "(0, 90] degrees"),
        ("reverse_turn", 0.0, "(0, 1]"),
        ("reverse_turn", 1.5, "(0, 1]"),
    ],
)
def test_bad_params_raise(field, value, allowed):
    bad = PARAMS.replace(**{field: value})
    with pytest.raises(ValueError, match=field) as err:
        bad.validate()
    assert allowed in str(err.value)
    with pytest.raises(ValueError, match=field):
        ENV.reset(jax.random.PRNGKey(0), bad)


def test_a_long_control_period_is_that_many_default_periods_in_one_decision():
    poses = np.array([[-0.7, -0.7, 0.0], [0.7, -0.7, 1.0], [0.2, 0.6, -2.0], [-0.6, 0.6, 3.0]])
    actions = np.array([FORWARD, LEFT, RIGHT, FORWARD])
    short = drive(poses, np.tile(actions, (10, 1)))
    long = drive(poses, actions[None], params=EXACT.replace(control_period=10 * PERIOD))
    # The same physics steps under the same wheel commands: the same pose, in one period.
    np.testing.assert_allclose(long["pose"][-1], short["pose"][-1], atol=1e-5)
    np.testing.assert_array_equal(long["steps"][-1], 1)
    np.testing.assert_array_equal(short["steps"][-1], 10)
    # Not a whole number of 8 ms physics steps: refused, naming the field.
    with pytest.raises(ValueError, match="control_period must be in whole multiples of the"):
        ENV.reset(jax.random.PRNGKey(0), PARAMS.replace(control_period=0.1))


def test_bad_env_construction_raises():
    with pytest.raises(ValueError, match="substeps"):
        KheperaEnv(substeps=4)
    with pytest.raises(ValueError, match="v_max"):
        KheperaEnv(KheperaParams(v_max=-1.0))


def test_action_meaning_follows_spec_2_6():
    assert ENV.num_actions == len(ACTION_MEANINGS) == 3
    hi = jnp.array([True, True, False, False])
    lo = jnp.array([True, False, True, False])
    np.testing.assert_array_equal(action_from_outputs(hi, lo), [FORWARD, RIGHT, LEFT, FORWARD])


def test_plot_arena_writes_a_picture(tmp_path):
    traj = np.stack([np.linspace(-0.8, 0.9, 20), np.linspace(-0.9, 0.8, 20)], axis=1)
    ax = plot_arena([traj, traj[::-1]], path=tmp_path / "arena.png")
    assert (tmp_path / "arena.png").stat().st_size > 1000
    assert len(ax.lines) >= 5  # light, goal, start, two trajectories
    ax = plot_arena([traj, traj[::-1]], labels=["seed 0", "seed 1"])
    assert {"seed 0", "seed 1"} <= {t.get_text() for t in ax.get_legend().get_texts()}
    with pytest.raises(ValueError, match="labels"):
        plot_arena([traj, traj], labels=["seed 0"])
