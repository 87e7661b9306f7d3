"""Khepera II sensors (SPEC 5.5), computed in JAX on device: 8 IR, 8 light, 2 bumpers.

Poses are the Webots Khepera2 proto's [WB] (`projects/robots/k-team/khepera2/protos/Khepera2.proto`,
R2021c). That proto is Y-up with the robot facing -z and +x on its right, and each device looks
along its local +x after a rotation theta about +y. In this env's body frame (+x forward, +y left,
z up) a device at proto (x, y, z) sits at forward = -z, left = -x, height = y, and looks at
heading theta - pi/2 (counter-clockwise from forward). SPEC 5.5 lists poses 0, 2, 5; the table
below reproduces them (63.2 deg left, forward, 68.5 deg right) and gives the other five.

Readings, each float32 in [0, 1] after noise and clipping:
- IR [WB]: lookup 1023 at 0 m -> 0 at 0.05 m on distance / f, with f = `ir_red_factor` (0.2 for
  the non-red walls, so the range is 0.01 m, [P]'s "range (0.01)"); scaled /1023.
- Light [WB]: irradiance E = P max(0, n.L) / (4 pi d^2) of a point bulb (P = 15 W, attenuation
  0 0 4pi), no occlusion; lookup 0 -> 500, 0.2 -> 10, saturating; scaled /500, so 1 = dark.
- Noise [WB]: Webots' lookup-table noise is Gaussian with a standard deviation relative to the
  response, so reading <- reading (1 + N(0, sigma)); a zero IR reading stays zero.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

# [WB] proto (x, y, z, theta) of ds0..ds7; ls0..ls7 share them, at y = 0.0169 instead of 0.017.
_PROTO_POSES = np.array(
    [
        [-0.027, 0.017, -0.015, 2.6743],
        [-0.021, 0.017, -0.022, 2.1657],
        [-0.007, 0.017, -0.029, 1.57],
        [0.007, 0.017, -0.029, 1.57],
        [0.021, 0.017, -0.022, 0.945697],
        [0.027, 0.017, -0.015, 0.375698],
        [0.007, 0.017, 0.029, -1.57],
        [-0.007, 0.017, 0.029, -1.57],
    ]
)
#: Sensor positions in the body frame, metres: (forward, left) [8, 2].
SENSOR_XY = np.stack([-_PROTO_POSES[:, 2], -_PROTO_POSES[:, 0]], axis=1)
#: Sensor headings, radians counter-clockwise from forward [8].
SENSOR_ANGLE = _PROTO_POSES[:, 3] - np.pi / 2
IR_HEIGHT = 0.017
LIGHT_HEIGHT = 0.0169
#: The sensors [P] feeds the learner: IR and light at positions 0, 2 and 5 (SPEC 2.1, 5.5).
INPUT_SENSORS = (0, 2, 5)

IR_MAX = 1023.0  # [WB] lookup: 1023 at 0 m ...
IR_RANGE = 0.05  # ... down to 0 at 0.05 m (before the red-factor division)
LIGHT_DARK = 500.0  # [WB] lookup: 500 at E = 0 ...
LIGHT_BRIGHT = 10.0  # ... down to 10 at E >= 0.2 (saturating)
LIGHT_SATURATION = 0.2

# Bumpers B1, B2 at +-45 deg front ([P] Fig. 8b); by default each covers the 90 deg quarter around
# its mount, so together they cover the front half of the body [A]
# (KheperaParams.bumper_half_width).
BUMPER_ANGLE = np.array([np.pi / 4, -np.pi / 4])
BUMPER_HALF_WIDTH_DEG = 45.0  # the default of KheperaParams.bumper_half_width

# Only geom group 0 (walls, box) reflects IR, so rays skip the robot and the floor (arena.xml).
_RAY_GROUPS = (1, 0, 0, 0, 0, 0)


def sensor_rays(pose: jax.Array, height: float) -> tuple[jax.Array, jax.Array]:
    """Device side: world origins [8, 3] and unit directions [8, 3] of the 8 sensors.

    pose: [3] (x, y, yaw) of the robot's body frame; the robot is taken as upright (it drives on a
    flat floor and its casters keep it level).
    """
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    fwd, left = jnp.asarray(SENSOR_XY[:, 0]), jnp.asarray(SENSOR_XY[:, 1])
    origin = jnp.stack(
        [pose[0] + c * fwd - s * left, pose[1] + s * fwd + c * left, jnp.full(8, height)], axis=1
    )
    heading = pose[2] + jnp.asarray(SENSOR_ANGLE)
    direction = jnp.stack([jnp.cos(heading), jnp.sin(heading), jnp.zeros(8)], axis=1)
    return origin, direction


def ir_distances(model: mjx.Model, data: mjx.Data, pose: jax.Array) -> jax.Array:
    """Device side: distance [8] from each IR sensor along its ray to a wall or the box, or -1.

    Uses `data.geom_xpos`/`geom_xmat` of the static obstacles only, which never move, so `data`
    may be stale for the robot itself.
    """
    origin, direction = sensor_rays(pose, IR_HEIGHT)
    dist, _ = jax.vmap(lambda p, v: mjx.ray(model, data, p, v, geomgroup=_RAY_GROUPS))(
        origin, direction
    )
    return dist


def ir_response(dist: jax.Array, red_factor: jax.Array | float) -> jax.Array:
    """Device side: noise-free IR readings [8] in [0, 1] from distances [8] (-1 = no hit)."""
    raw = jnp.interp(dist / red_factor, jnp.array([0.0, IR_RANGE]), jnp.array([IR_MAX, 0.0]))
    return jnp.where(dist >= 0, raw / IR_MAX, 0.0)


def light_response(pose: jax.Array, light_pos: jax.Array, power: jax.Array | float) -> jax.Array:
    """Device side: noise-free light readings [8] in [0, 1] (1 = dark), bulb at light_pos [3]."""
    origin, normal = sensor_rays(pose, LIGHT_HEIGHT)
    to_light = light_pos - origin
    d2 = jnp.sum(to_light**2, axis=1)
    cos = jnp.maximum(0.0, jnp.sum(normal * to_light, axis=1) / jnp.sqrt(d2))
    irradiance = power * cos / (4 * jnp.pi * d2)
    raw = jnp.interp(
        irradiance,
        jnp.array([0.0, LIGHT_SATURATION]),
        jnp.array([LIGHT_DARK, LIGHT_BRIGHT]),
    )
    return raw / LIGHT_DARK


def with_noise(key: jax.Array, reading: jax.Array, sigma: jax.Array | float) -> jax.Array:
    """Device side: reading [n] x (1 + N(0, sigma)), clipped to [0, 1] (module docstring)."""
    noisy = reading * (1.0 + sigma * jax.random.normal(key, reading.shape))
    return jnp.clip(noisy, 0.0, 1.0)


def bumper_hits(
    data: mjx.Data, chassis: int, robot_body: int, half_width_deg=BUMPER_HALF_WIDTH_DEG
) -> jax.Array:
    """Device side: bool [2] (B1 front-left, B2 front-right), from MJX contact data.

    A bumper fires when the chassis touches an obstacle (contact distance < 0) at a bearing within
    `half_width_deg` of its mount (by default its quarter). The contact list and `xpos`/`xquat`
    come from the same forward pass at the start of the last `mjx.step`, so both describe the same
    pose. MJX keeps contacts on the JAX implementation's data (`data._impl.contact`, as MJX's own
    constraint code reads them).
    """
    contact = data._impl.contact
    mine = (contact.geom[:, 0] == chassis) | (contact.geom[:, 1] == chassis)
    touching = mine & (contact.dist < 0)
    rel = contact.pos[:, :2] - data.xpos[robot_body, :2]
    bearing = jnp.arctan2(rel[:, 1], rel[:, 0]) - yaw(data.xquat[robot_body])
    offset = wrap_angle(bearing[:, None] - jnp.asarray(BUMPER_ANGLE)[None, :])
    return jnp.any(touching[:, None] & (jnp.abs(offset) <= jnp.deg2rad(half_width_deg)), axis=0)


def pose_of(qpos: jax.Array) -> jax.Array:
    """Device side: the robot's pose (x, y, yaw) [3] from its free joint's qpos [7]."""
    return jnp.stack([qpos[0], qpos[1], yaw(qpos[3:7])])


def yaw(quat: jax.Array) -> jax.Array:
    """Device side: heading [] about z of a unit quaternion [4] (w, x, y, z)."""
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y**2 + z**2))


def wrap_angle(angle: jax.Array) -> jax.Array:
    """Device side: angle(s) wrapped to [-pi, pi)."""
    return jnp.mod(angle + jnp.pi, 2 * jnp.pi) - jnp.pi
