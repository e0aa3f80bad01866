"""GenMOS robot clients: thin adapters from a robot SDK to :mod:`genmos.client`.

Installed as the package ``genmos_clients`` (``pip install genmos[spot]``,
``genmos[movo]``, ``genmos[ur5e]``). Each adapter implements the
:class:`genmos.client.robot.Robot` protocol and runs the shared
:class:`genmos.client.loop.SearchLoop` through :mod:`genmos.client.runner`; none
imports the server, planner or octree packages.
"""
