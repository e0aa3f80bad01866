"""The simulated world and robot, the sim client CLI and the demo (docs/simulator.md).

``scene`` (scene files), ``geometry`` (ground-truth ray tests), ``robot``
(``SimWorld``, ``SimRobot``), ``agent_config`` (scene -> agent config),
``trial`` (one trial over gRPC, summaries), ``cli`` (``genmos sim``),
``demo`` and ``picture`` (``genmos demo``). Uses ``genmos.client`` only;
never ``genmos.octree`` or the server for ground truth.
"""
