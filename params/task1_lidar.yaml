# Task 1 with a 360-degree lidar in place of the Kinect (issue 23): a Turtlebot 3's LDS-01 or a Kobuki with an
# RPLidar, 360 rays over the full circle, 0.12-3.5 m, 5 Hz (lfd.world.maps.SENSOR_KINDS). Everything else is
# params/task1.yaml's.
extends: task1
sensor:
  kind: lidar
