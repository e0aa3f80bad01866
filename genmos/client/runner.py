"""The shared command line of every robot client (``genmos-spot``, ``genmos-movo``, ``genmos-ur5e``).

A robot client supplies its own arguments and a context manager that connects
to the robot and yields a :class:`~genmos.client.robot.Robot`; this module does
the rest, once for all of them: read the config file, split off the robot's
own section, connect to the GenMOS server, run :class:`SearchLoop`, print the
result as JSON, and turn Ctrl-C / SIGTERM into a clean stop (the loop's
``finally`` calls ``robot.stop()``, then the robot context closes) before exit.

Config file: an agent config (sent to the server as is) plus one top-level
section named after the robot (``spot:``, ``movo:``, ``ur5e:``) holding the
client's own settings; that section is removed before the config is sent.

Exit codes: 0 every target found; 1 the search ended without finding every
target (step or time budget); 2 the robot failed or an error stopped the search
(the message says which); 130 interrupted (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from genmos.client.client import GenMOSClient
from genmos.client.errors import GenMOSClientError
from genmos.client.loop import SearchLoop, SearchResult, StepRecord
from genmos.client.robot import Robot
from genmos.client.types import Find

log = logging.getLogger("genmos.client.runner")

MakeRobot = Callable[[argparse.Namespace, dict], contextlib.AbstractContextManager[Robot]]


class ConfigError(ValueError):
    """The client's config file is unreadable or its robot section is malformed."""


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a mapping key given twice (PyYAML keeps the last silently)."""


def _construct_unique_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise ConfigError(f"key {key!r} is given twice (line {key_node.start_mark.line + 1})")
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)


def split_config(text: str, section: str) -> tuple[str, dict]:
    """Split a robot config file into (agent config YAML for the server, the ``section`` dict).

    The section may be absent (an empty dict is returned). Raises ConfigError on bad YAML,
    a key given twice, a top level that is not a mapping, or a section that is not a mapping.
    """
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise ConfigError(f"config is not valid YAML: {e}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config must be a YAML mapping, got {type(data).__name__}")
    own = data.pop(section, None)
    if own is None:
        own = {}
    if not isinstance(own, dict):
        raise ConfigError(f"config section {section!r} must be a mapping, got {type(own).__name__}")
    return yaml.safe_dump(data, sort_keys=False), own


def base_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The arguments every robot client shares; the client adds its own robot connection flags."""
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("--config", required=True, type=Path, help="agent config + robot section (YAML)")
    p.add_argument("--server", default="127.0.0.1:50051", help="GenMOS server host:port (default %(default)s)")
    p.add_argument("--robot-id", default=None, help="agent id on the server (default: the section's robot_id or the program name)")
    p.add_argument("--max-steps", type=_positive_int, default=100, help="planned actions at most (default %(default)s)")
    p.add_argument("--time-budget", type=_positive_float, default=None, help="stop after this many seconds")
    p.add_argument("--retry-failed-moves", type=_nonneg_int, default=3,
                   help="failed moves tolerated (each reported aborted and replanned) before the robot counts as failed")
    p.add_argument("--keep-agent", action="store_true", help="keep the agent on the server after the search")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def _positive_int(s: str) -> int:
    v = int(s)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {s}")
    return v


def _nonneg_int(s: str) -> int:
    v = int(s)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {s}")
    return v


def _positive_float(s: str) -> float:
    v = float(s)
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {s}")
    return v


def _log_step(rec: StepRecord) -> None:
    what = f"find {','.join(rec.action.object_ids)}" if isinstance(rec.action, Find) else (
        f"move to node {rec.action.node_id} at {tuple(round(v, 2) for v in rec.action.goal.position)}")
    log.info("step %d: %s -> %s%s (plan %.2fs)", rec.step, what, "ok" if rec.ok else "FAILED",
             f", confirmed {list(rec.confirmed)}" if rec.confirmed else "", rec.plan_s)


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM raises KeyboardInterrupt in the main thread, so the same clean stop runs."""
    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")
    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def result_json(result: SearchResult) -> dict[str, Any]:
    """The JSON object a client prints when the search ends."""
    return {
        "success": result.success,
        "found": list(result.found),
        "false_finds": result.false_finds,
        "steps": result.steps,
        "reason": result.reason,
        "planning_time_s": round(result.planning_time_s, 3),
        "update_time_s": round(result.update_time_s, 3),
        "elapsed_s": round(result.elapsed_s, 3),
    }


def run_client(
    parser: argparse.ArgumentParser,
    section: str,
    make_robot: MakeRobot,
    argv: Sequence[str] | None = None,
    make_client: Callable[[argparse.Namespace], GenMOSClient] | None = None,
) -> int:
    """Parse ``argv``, connect robot and server, run the search, print JSON; returns the exit code.

    ``make_robot(args, section_dict)`` returns a context manager yielding the connected Robot
    (it releases the robot on exit: lease, power, sockets). ``make_client(args)`` builds the
    GenMOS client (default: ``GenMOSClient(args.server)``).
    """
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        agent_yaml, own = split_config(args.config.read_text(), section)
    except OSError as e:
        print(f"{parser.prog}: cannot read --config {args.config}: {e.strerror}", file=sys.stderr)
        return 2
    except ConfigError as e:
        print(f"{parser.prog}: {args.config}: {e}", file=sys.stderr)
        return 2
    robot_id = args.robot_id or own.get("robot_id") or parser.prog
    client = make_client(args) if make_client else GenMOSClient(args.server)
    try:
        with _sigterm_as_interrupt(), make_robot(args, own) as robot:
            loop = SearchLoop(
                client, robot, str(robot_id), agent_yaml,
                max_steps=args.max_steps, time_budget_s=args.time_budget,
                on_step=_log_step, keep_agent=args.keep_agent,
                retry_failed_moves=args.retry_failed_moves,
            )
            result = loop.run()
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted; the robot was stopped", file=sys.stderr)
        return 130
    except GenMOSClientError as e:
        print(f"{parser.prog}: GenMOS server error: {e}", file=sys.stderr)
        return 2
    except Exception as e:
        log.debug("robot client failed", exc_info=True)
        print(f"{parser.prog}: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    finally:
        client.close()
    print(json.dumps(result_json(result)))
    if result.success:
        return 0
    if result.reason == "robot_failed":
        print(f"{parser.prog}: the robot failed; see the log above", file=sys.stderr)
        return 2
    return 1
