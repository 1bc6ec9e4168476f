# Task 2 with a 360-degree lidar in place of the Kinect (issue 23): a Turtlebot 3's LDS-01 or a Kobuki with an
# RPLidar, 360 rays over the full circle, 0.12-3.5 m, 5 Hz (lfd.world.maps.SENSOR_KINDS). Everything else is
# params/task2.yaml's.
extends: task2
sensor:
  kind: lidar
