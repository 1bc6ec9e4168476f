"""The learned policy on a ROS 1 graph: nodes for the simulated Turtlebot and the policy, and what runs them.

``rospy`` and the message packages come from Debian (ROS 1 Noetic, :data:`lfd.optional.ROS_APT`) and are reached
through :mod:`lfd.optional` on first use, never at ``import lfd``:

- :mod:`lfd.ros.graph`: rospy and the message types, the master (is it there, what runs on it), exact stamps, the
  conversions between messages and the arrays of :mod:`lfd.world.sim` and :mod:`lfd.policies`;
- :mod:`lfd.ros.launch`: the processes of a graph (a master on 127.0.0.1 at a free port, nodes in one process
  group of their own), stopped together, also when their parent dies;
- :mod:`lfd.ros.sim`: ``lfd ros sim``, the pybullet world as a robot: ``/odom``, ``/scan``, ``/tf``, ``/clock``
  out, ``/cmd_vel`` in, in real time or in lockstep (each command period waits for the policy's command);
- :mod:`lfd.ros.drive`: ``lfd ros drive``, a learned policy turning ``/odom`` and ``/scan`` into ``/cmd_vel``;
- :mod:`lfd.ros.demonstrate`: ``lfd ros demonstrate``, the costmap demonstrator driving the sim node, recorded
  with ``rosbag record``;
- :mod:`lfd.ros.session`: ``lfd ros try``, a master, the sim and drive nodes, N starts in lockstep, a summary in the
  form of ``lfd rollout``'s.

``docs/notes/ros.md`` has the node graph, the protocol between the nodes and what changes on a real Turtlebot.
"""
