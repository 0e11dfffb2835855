"""The live browser viewer (viser) of the robot transport demo: ``detc view``.

Modules, by job:

* ``source``: the interface to the simulation shown (Frame, the Source protocols);
* ``session``: the live run (SimSession) and the replay of a log (ReplaySession);
* ``runner``: the simulation thread and its pacing (SimRunner, injectable clock);
* ``scene``: the 3D scene (SceneSync); ``geometry``: meshes from MuJoCo geoms and terrain;
* ``page``: the charts, the controls and the Viewer (the ``detc view`` command that builds
  it is detc.view_command).

viewer imports robots, models and controllers; none of them imports viewer.
"""
