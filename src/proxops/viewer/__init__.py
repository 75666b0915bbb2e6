"""The live and replay 3D web viewer (viser, bound to 127.0.0.1 by default).

`proxops.viewer.track` turns a trial's recorded steps into the series the
viewer shows (no viser import); `proxops.viewer.app` serves the scene. The
simulation never imports this package: with no viewer attached it costs nothing.
"""
