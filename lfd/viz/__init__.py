"""Every matplotlib figure of the project, one module per stage; :mod:`.ellipses` is the one ellipse helper
(numpy outlines for rerun and matplotlib patches alike)."""
