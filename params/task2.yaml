# Task 2 of Zhang et al. 2016 (§5): two obstacles, gap at the bottom of the first and at the top of the second.
# Units SI, frame: origin at the arena's lower-left corner, x to the right (the robot's direction of travel), y up.
name: task2
arena:
  width: 6.0            # m
  height: 6.0           # m
  wall_thickness: 0.1   # m, walls stand outside [0, width] x [0, height]
  wall_height: 0.5      # m
obstacles:
  - {xmin: 2.5, xmax: 3.0, ymin: 1.2, ymax: 6.0, height: 0.5}
  - {xmin: 4.0, xmax: 4.5, ymin: 0.0, ymax: 4.8, height: 0.5}
goal: [5.3, 3.0]        # m
start_region: {xmin: 0.5, xmax: 2.0, ymin: 2.0, ymax: 3.5}
robot:
  radius: 0.177          # m, Kobuki base
  height: 0.4            # m
  mass: 6.0              # kg
  wheel_radius: 0.035    # m
  wheel_separation: 0.230 # m
  v_max: 0.7             # m/s
  omega_max: 3.141592653589793  # rad/s
sensor:
  kind: depth            # "depth": Kinect v1, the values below; "lidar": 360°, 0.12-3.5 m, 5 Hz (task1_lidar.yaml)
  fov: 0.994837673636768 # rad (57 degrees, Kinect v1)
  range_min: 0.45        # m
  range_max: 4.0         # m
  n_rays: 64
  full_circle: false     # true: 360-degree scan for studies
  rate: 10.0             # Hz, sensor log rate
  height: 0.3            # m above the ground
simulation:
  time_step: 0.01        # s, fixed physics step
  command_rate: 20.0     # Hz
  goal_tolerance: 0.15   # m
  time_limit: 60.0       # s
  drive: velocity        # "velocity": first-order response + exact arcs, pybullet for contacts (fast);
                         # "wheels": the URDF's wheeled multibody with full physics (lfd.world.sim)
demonstration:
  idle_before: [1.0, 3.0]   # s, uniform range of idle time before moving
  idle_after: [1.0, 3.0]    # s, uniform range of idle time after arriving
  odometry_noise: 0.0       # std of the Gaussian noise on odometry v [m/s] and omega [rad/s]
  depth_noise: 0.0          # std of the Gaussian noise on depth ranges [m]
  grid_resolution: 0.05     # m, occupancy grid cell
  cost_decay: 0.15          # m, length scale of the costmap's exponential decay away from obstacles
  cost_weight: 5.0          # costmap weight relative to distance
# A box that crosses the demonstrations' last leg (down from the top gap to the goal at x ~ 5.3) from the right
# wall toward box B, when the robot comes down there (~22 s into a rollout), and stops clear of that leg. (It
# must not block: the corridor between the boxes is 1 m wide, and a 0.4 m box in it leaves 0.3 m either side,
# less than the robot's 0.354 m diameter.)
moving_obstacle:
  size: [0.4, 0.4]          # m, box footprint (x, y)
  start: [5.75, 3.8]        # m, centre at t_start
  velocity: [-0.15, 0.0]    # m/s
  t_start: 19.0             # s after the rollout starts
  t_end: 25.6               # s; the box stops there, centre x = 4.76 (footprint 0.06 m from box B)
