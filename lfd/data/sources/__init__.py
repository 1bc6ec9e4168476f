"""Where demonstrations come from: ``sim`` (today's demonstrator), ``rosbag``, ``csv`` and ``lasa``.

Each source module returns :class:`lfd.data.RawDemos`; the heavy or optional imports (pybullet, rosbags) stay
inside the module that needs them.
"""
