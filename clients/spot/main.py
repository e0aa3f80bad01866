"""``genmos-spot``: 3D object search with a Boston Dynamics Spot (with arm) through GenMOS.

    BOSDYN_CLIENT_USERNAME=user BOSDYN_CLIENT_PASSWORD=... \\
        genmos-spot --config configs/spot.yaml --robot HOST [--server ADDR]

Credentials come from the environment only. The config file is the agent
config plus a ``spot:`` section (clients/spot/settings.py; clients/spot/README.md).
Exit codes are the runner's: 0 all found, 1 budget, 2 failure, 130 interrupted.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

from genmos.client.runner import base_parser, run_client

from .connection import connect
from .detector import NetworkComputeBridgeDetector, NoDetector
from .robot import RegionBox, SpotRobot
from .settings import SettingsError, parse_settings

SECTION = "spot"


def build_parser():
    p = base_parser("genmos-spot", "Search for objects with Spot's gripper camera, planned by a GenMOS server. "
                    "Credentials: BOSDYN_CLIENT_USERNAME / BOSDYN_CLIENT_PASSWORD in the environment.")
    p.add_argument("--robot", required=True, metavar="HOST", help="Spot's address (e.g. 192.168.80.3)")
    return p


def region_and_targets(agent: dict) -> tuple[RegionBox, list[str]]:
    """The search region box and target ids from the agent config (the cloud is cropped to the box)."""
    region = agent.get("search_region") or {}
    size = region.get("region_size")
    if not (isinstance(size, (list, tuple)) and len(size) == 3):
        raise SettingsError("the agent config needs search_region.region_size [w, l, h] (metres): "
                            "the Spot client crops its point clouds to the region")
    center = region.get("center")
    objects = agent.get("objects") or []
    ids = [o.get("id") for o in objects if isinstance(o, dict) and o.get("id")]
    if not ids:
        raise SettingsError("the agent config lists no objects (objects: [{id: ..., size: ...}])")
    return RegionBox(tuple(float(v) for v in size), tuple(float(v) for v in center) if center else None), ids


@contextlib.contextmanager
def make_robot(args, section: dict):
    settings = parse_settings(section)
    region, ids = region_and_targets(args.agent_config)
    ncb = settings.detector.type == "network_compute_bridge"
    with connect(args.robot, settings, need_ncb=ncb) as conn:
        detector = (NetworkComputeBridgeDetector(conn.ncb, settings.detector, settings.hand.color_source,
                                                 settings.rpc_timeout_s) if ncb else NoDetector())
        yield SpotRobot(conn, settings, region, ids, detector)


def main(argv: Sequence[str] | None = None) -> int:
    return run_client(build_parser(), SECTION, make_robot, argv)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
