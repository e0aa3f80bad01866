"""GenMOS client for the UR5e over Viam (``viam-sdk``): ``genmos-ur5e`` (see README.md).

Modules: ``config`` (the ``ur5e:`` section), ``connection`` (the SDK's event loop thread and
dialing), ``conversions`` (Viam poses <-> GenMOS poses), ``pcd`` (point clouds), ``images``,
``detector`` (vision-service labels), ``motion`` (mount, snapping, levelling), ``robot``
(the Robot protocol), ``main`` (the console script).
"""
