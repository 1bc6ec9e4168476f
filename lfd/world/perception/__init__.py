"""What a robot makes of its scan and odometry, knowing the static map: where it is and what moves around it.

- :mod:`~lfd.world.perception.field` -- the likelihood field of a map (distance from any point to the nearest
  wall or box, on a grid) and the world points of a scan;
- :mod:`~lfd.world.perception.localisation` -- a particle filter in the manner of AMCL (odometry motion model,
  likelihood-field sensor model, resampling when the effective sample size drops), vectorised over particles and
  robots;
- :mod:`~lfd.world.perception.tracking` -- moving obstacles from the scan: the points the static map does not
  explain, cut into segments and tracked by a constant-velocity Kalman filter each, with their footprint.

Everything here is batched over robots with elementwise arithmetic (and per-robot random streams), so a robot's
estimate is the same whether it runs alone or beside others, as the simulator's numbers are.
"""
