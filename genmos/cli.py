"""The ``genmos`` command line: ``serve | sim | demo | view | bench | config-docs``.

Each subcommand lives in its own module and is imported only when used, so
``genmos bench octree`` does not pay for gRPC and ``genmos serve`` does not
pay for the simulator.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> module with ``add_arguments(parser)`` and ``run(args) -> int``
_COMMANDS = {
    "serve": ("genmos.server.main", "run the GenMOS gRPC server"),
    "sim": ("genmos.sim.cli", "run simulated search trials against a server"),
    "demo": ("genmos.sim.demo", "one simulated search end to end, with a picture"),
    "view": ("genmos.record.view", "open Rerun recordings of searches (or say how, without a display)"),
    "config-docs": ("genmos.config_docs", "write docs/config.md (the agent config reference) from the schema"),
}
# ``genmos bench NAME``: NAME -> module with ``add_arguments(parser)`` and ``run(args) -> int``
_BENCHES = {
    "octree": ("genmos.bench.octree", "octree belief, occupancy and camera timings"),
    "planner": ("genmos.bench.planner", "planner simulations per second and plan time"),
    "server": ("genmos.bench.server", "RPC latencies over loopback"),
    "fairness": ("genmos.bench.fairness", "one robot's latency while other robots load the server"),
    "thesis": ("genmos.bench.thesis", "the thesis simulation table"),
    "load": ("genmos.bench.load", "PlanAction throughput and latency with 1..N robot processes"),
    "hierarchical": ("genmos.bench.hierarchical", "hierarchical 2D + 3D search vs flat 3D on the large scenes"),
    "suite": ("genmos.bench.suite", "every scene x every planner type, paired seeds, into docs/benchmarks.md"),
}


def _load(module: str):
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name == module:
            return None  # not built yet
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="genmos", description="GenMOS: 3D multi-object search service")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_text) in _COMMANDS.items():
        mod = _load(module)
        if mod is None:
            continue
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    bench = sub.add_parser("bench", help="benchmarks that print JSON", description="benchmarks that print JSON")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    for name, (module, help_text) in _BENCHES.items():
        mod = _load(module)
        if mod is None:
            continue
        p = bench_sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; a bad input file (scene, config) prints its message, not a traceback, and gives 2."""
    from genmos.errors import InvalidInputError

    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except InvalidInputError as e:
        print(f"genmos {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
