"""``genmos-ur5e``: run a GenMOS search on a UR5e (or any Viam arm with a wrist camera).

    genmos-ur5e --config configs/ur5e.yaml --viam ADDR [--server ADDR]

The API key and its id come from the environment (``VIAM_API_KEY``, ``VIAM_API_KEY_ID``),
never from the command line. Exit codes are the runner's (0 found, 1 budget, 2 failure,
130 interrupted); a bad ``ur5e:`` section or a failed connection exits 2 with one line.
"""

from __future__ import annotations

import contextlib
import sys

import yaml
from genmos_clients.ur5e.config import parse_config
from genmos_clients.ur5e.connection import ViamConnectionError, connect
from viam.errors import ResourceNotFoundError

from genmos.client.runner import base_parser, run_client

PROG = "genmos-ur5e"


def _agent_region(config_path) -> tuple[list[str], tuple | None]:
    """(object ids, search region box or None) from the agent part of the config file."""
    data = yaml.safe_load(config_path.read_text()) or {}
    ids = [str(o["id"]) for o in data.get("objects") or [] if isinstance(o, dict) and "id" in o]
    reg = data.get("search_region") or {}
    center, size = reg.get("center"), reg.get("region_size")
    if center is None or size is None:
        return ids, None
    c, s = [float(v) for v in center], [float(v) for v in size]
    return ids, (tuple(ci - si / 2 for ci, si in zip(c, s)), tuple(ci + si / 2 for ci, si in zip(c, s)))


def make_robot(args, section):
    """Context manager: connect to the Viam machine at ``--viam`` and yield a UR5eRobot."""
    from genmos_clients.ur5e.robot import UR5eRobot

    cfg = parse_config(section)
    targets, region = _agent_region(args.config)
    crop = (cfg.cloud.crop_min, cfg.cloud.crop_max) if cfg.cloud.crop_min is not None else region

    @contextlib.contextmanager
    def _robot():
        with connect(args.viam, cfg.connection) as (sdk, machine):
            try:
                robot = UR5eRobot(sdk, machine, cfg, targets, crop)
            except ResourceNotFoundError as e:
                names = sorted(f"{r.subtype}/{r.name}" for r in machine.resource_names)
                raise ViamConnectionError(f"{e.message}: check the resource names in the ur5e: section "
                                          f"(the machine has {', '.join(names)})") from None
            yield robot

    return _robot()


def main(argv: list[str] | None = None) -> int:
    parser = base_parser(PROG, "GenMOS 3D object search on a Viam arm (UR5e) with a wrist camera")
    parser.add_argument("--viam", required=True, metavar="ADDR",
                        help="the Viam machine's address (e.g. my-ur5e-main.abc123.viam.cloud, or host:port "
                             "with ur5e.connection.disable_webrtc); API key from VIAM_API_KEY / VIAM_API_KEY_ID")
    return run_client(parser, "ur5e", make_robot, argv)


if __name__ == "__main__":
    sys.exit(main())
