"""Recording simulated searches: an in-process server that records, and the trials' ground truth.

The server cannot know where simulated targets really are, so the simulator
adds them to the agent's recording itself (static entities under ``truth/``,
which the viewer can toggle apart from the agent's ``world/``). That needs the
server's recorder, so recorded simulations use the in-process server.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def recording_connect(record_dir: str | Path, view_url: str | None = None) -> Iterator[tuple[object, str, object]]:
    """(client, address, server): a ``GenMOSClient`` to a server started in this process on a free
    loopback port that records every agent into ``record_dir``. The recordings are complete
    (flushed and closed) when the context exits."""
    from genmos.client import GenMOSClient
    from genmos.server import ServerSettings, create_server

    server, port = create_server(ServerSettings(host="127.0.0.1", port=0, record_dir=str(record_dir),
                                                view_url=view_url))
    address = f"127.0.0.1:{port}"
    client = GenMOSClient(address)
    try:
        yield client, address, server
    finally:
        with contextlib.suppress(Exception):
            client.close()
        server.stop(0.5)


def with_truth(server, robot_id: str, on_step: Callable | None = None) -> Callable:
    """A ``run_trial`` ``on_step(robot, *args)`` callback that first logs the trial's ground truth
    (true target boxes, obstacle boxes) into ``robot_id``'s recording on ``server`` (once), then
    calls ``on_step``. The truth entities are static, so they hold for every step."""
    logged = []

    def step(robot, *args, **kwargs):
        if not logged:
            logged.append(True)
            log_truth(server, robot_id, robot)
        if on_step is not None:
            on_step(robot, *args, **kwargs)

    return step


def log_truth(server, robot_id: str, robot) -> None:
    """Log ``robot``'s (a ``SimRobot``) scene truth into the recording of the agent ``robot_id``."""
    scene = robot.scene
    positions = robot.world.positions
    objects = {o.id: (np.asarray(positions[o.id], dtype=np.float64), np.asarray(o.size, dtype=np.float64))
               for o in scene.objects if o.id in positions}
    entry = server.registry.get(robot_id)
    with entry.lock:
        server.recorder.truth(entry, objects, scene.obstacle_arrays())
