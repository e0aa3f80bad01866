"""``genmos-movo --config configs/movo.yaml --rosbridge ws://HOST:9090 [--server ADDR]``.

Connects to the MOVO's rosbridge, runs the GenMOS search loop against the server, prints
the result as JSON. Exit codes as :mod:`genmos.client.runner` (0 found, 1 budget, 2 failure
such as an unreachable rosbridge, 130 interrupted).
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Sequence
from urllib.parse import urlparse

import yaml

from genmos.client.runner import base_parser, run_client, split_config

from .robot import MovoRobot
from .settings import MovoSettings


def _rosbridge_url(text: str) -> str:
    u = urlparse(text)
    if u.scheme not in ("ws", "wss") or not u.hostname:
        raise argparse.ArgumentTypeError(f"must be a websocket URL like ws://HOST:9090, got {text!r}")
    try:
        _ = u.port  # raises on a malformed port
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad port in {text!r}") from None
    return text


def build_parser() -> argparse.ArgumentParser:
    p = base_parser("genmos-movo", "3D object search with a Kinova MOVO (ROS 1) through rosbridge.")
    p.add_argument("--rosbridge", required=True, type=_rosbridge_url,
                   help="rosbridge websocket URL of the robot, e.g. ws://movo2:9090")
    return p


def search_region(config_text: str):
    """(center or None, region_size) of the agent config's search region, or None."""
    agent_yaml, _ = split_config(config_text, "movo")
    region = (yaml.safe_load(agent_yaml) or {}).get("search_region") or {}
    if "region_size" not in region:
        return None
    return region.get("center"), region["region_size"]


@contextlib.contextmanager
def make_robot(args: argparse.Namespace, section: dict):
    settings = MovoSettings.from_dict(section)
    robot = MovoRobot(settings, args.rosbridge, region=search_region(args.config.read_text()))
    with robot:
        yield robot


def main(argv: Sequence[str] | None = None) -> int:
    return run_client(build_parser(), "movo", make_robot, argv)


if __name__ == "__main__":
    raise SystemExit(main())
