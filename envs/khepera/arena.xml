<!--
  Khepera II arena of Howard, Bull & Lanzi, Sect. 9 (SPEC 5.5, 9.1), for MuJoCo MJX.

  Frame: x east, y north, z up; the robot's body frame has +x forward, +y left, origin on the floor
  under its centre (as the Webots Khepera2 proto).

  Collision filtering keeps MJX's contact list small: bit 1 = floor <-> wheels and casters,
  bit 2 = walls and box <-> chassis. Nothing else collides.
  Geom groups: 0 = obstacles that the IR rays see (walls, box), 1 = robot, 2 = floor.
  MJX's ray skips geoms with alpha 0, so obstacles must stay visible.

  MJX has no box-cylinder collision, so the chassis collides as a sphere of the cylinder's radius
  centred at the cylinder's mid-height. Against the vertical faces of the walls and the 0.15 m box
  (both taller than the sphere) its contacts are the cylinder's: same plan-view circle, same height.
  The cylinder itself is a visual geom, and the inertia is the cylinder's (set explicitly).
  Wheels collide as spheres of the wheel radius (one contact each, cheaper than plane-cylinder).
-->
<mujoco model="khepera_arena">
  <compiler angle="radian" autolimits="true"/>
  <!-- The env sets timestep = control period 64 ms / substeps (SPEC 5.5); 8 ms is its default:
       16 ms bounces off the walls, 8 ms and 4 ms agree to 0.1 mm at contact. Newton converges in
       a few iterations here, and MJX pays for every one it is allowed. -->
  <option timestep="0.008" integrator="implicitfast" cone="pyramidal" iterations="4"
          ls_iterations="8"/>

  <default>
    <default class="obstacle">
      <geom type="box" contype="2" conaffinity="0" group="0" rgba="0.6 0.6 0.6 1"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <!-- mjx.ray indexes mat_rgba, and fails on a model with no material at all. -->
    <material name="floor" rgba="0.9 0.9 0.85 1"/>
  </asset>

  <worldbody>
    <geom name="floor" type="plane" size="1.1 1.1 0.05" contype="1" conaffinity="0" group="2"
          material="floor"/>
    <!-- Inner faces at x, y = +-1: the arena [-1, 1]^2 (SPEC 5.5). -->
    <geom name="wall_east" class="obstacle" pos="1.025 0 0.05" size="0.025 1.05 0.05"/>
    <geom name="wall_west" class="obstacle" pos="-1.025 0 0.05" size="0.025 1.05 0.05"/>
    <geom name="wall_north" class="obstacle" pos="0 1.025 0.05" size="1.05 0.025 0.05"/>
    <geom name="wall_south" class="obstacle" pos="0 -1.025 0.05" size="1.05 0.025 0.05"/>
    <!-- Corners (+-0.4, +-0.4), 0.15 m tall (SPEC 5.5). -->
    <geom name="box" class="obstacle" pos="0 0 0.075" size="0.4 0.4 0.075" rgba="0.5 0.35 0.25 1"/>

    <body name="robot" pos="-0.8 -0.8 0">
      <freejoint name="root"/>
      <!-- Khepera II: about 80 g; cylinder 0.07 m diameter, 0.03 m high (SPEC 5.5), bottom 4 mm
           above the floor as the proto's bounding cylinder. -->
      <inertial pos="0 0 0.019" mass="0.07" diaginertia="2.67e-5 2.67e-5 4.29e-5"/>
      <geom name="chassis" type="sphere" size="0.035" pos="0 0 0.019" contype="0" conaffinity="2"
            group="1" rgba="0 0 0 0"/>
      <geom name="chassis_visual" class="visual" type="cylinder" size="0.035 0.015" pos="0 0 0.019"
            rgba="0.22 0.71 0.13 1"/>
      <!-- Casters take no friction: priority 1 makes theirs (condim 1) win over the floor's
           (SPEC 9.1: otherwise the pair's higher friction drags the robot). -->
      <geom name="caster_front" type="sphere" size="0.003" pos="0.025 0 0.003" priority="1"
            condim="1" contype="0" conaffinity="1" group="1" rgba="0.2 0.2 0.2 1"/>
      <geom name="caster_back" type="sphere" size="0.003" pos="-0.025 0 0.003" priority="1"
            condim="1" contype="0" conaffinity="1" group="1" rgba="0.2 0.2 0.2 1"/>
      <!-- Wheels: radius 0.0075 m at +-0.026 m [WB]; positive rotation about +y drives forward. -->
      <body name="wheel_left" pos="0 0.026 0.0075">
        <joint name="wheel_left" type="hinge" axis="0 1 0" armature="5e-6" damping="0"/>
        <inertial pos="0 0 0" mass="0.005" diaginertia="1.4e-7 1.4e-7 1.4e-7"/>
        <geom name="wheel_left" type="sphere" size="0.0075" contype="0" conaffinity="1" group="1"
              friction="1 0.005 0.0001" rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.0075 0.0015" quat="0.7071068 0.7071068 0 0"
              rgba="0.3 0.3 0.3 1"/>
      </body>
      <body name="wheel_right" pos="0 -0.026 0.0075">
        <joint name="wheel_right" type="hinge" axis="0 1 0" armature="5e-6" damping="0"/>
        <inertial pos="0 0 0" mass="0.005" diaginertia="1.4e-7 1.4e-7 1.4e-7"/>
        <geom name="wheel_right" type="sphere" size="0.0075" contype="0" conaffinity="1" group="1"
              friction="1 0.005 0.0001" rgba="0 0 0 0"/>
        <geom class="visual" type="cylinder" size="0.0075 0.0015" quat="0.7071068 0.7071068 0 0"
              rgba="0.3 0.3 0.3 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Velocity-controlled wheels (SPEC 9.1); ctrl in rad/s, v_max 10 rad/s [WB]. The torque cap
         (with the wheels' 5e-6 armature, standing in for the gear motors) keeps the wheels below
         the floor's grip: a full reversal takes one 64 ms period, without wheel spin, pitching,
         or the heading jumps that a spinning wheel causes (measured in C MuJoCo at 8 ms and 4 ms:
         0.05 deg of heading drift over five reversals). -->
    <velocity name="wheel_left" joint="wheel_left" kv="0.002" forcerange="-0.003 0.003"
              ctrlrange="-20 20"/>
    <velocity name="wheel_right" joint="wheel_right" kv="0.002" forcerange="-0.003 0.003"
              ctrlrange="-20 20"/>
  </actuator>
</mujoco>
