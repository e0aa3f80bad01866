"""``genmos serve``: run the GenMOS gRPC server until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import logging

from genmos.server.app import DEFAULT_MAX_MESSAGE_BYTES, ServerSettings, serve


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="bind address (default loopback)")
    parser.add_argument("--port", type=int, default=50051, help="port; 0 = any free port")
    parser.add_argument("--max-workers", type=int, default=16, help="RPC worker threads")
    parser.add_argument(
        "--max-message-mb", type=float, default=DEFAULT_MAX_MESSAGE_BYTES / 2**20,
        help="send/receive message limit, MiB (default 64)",
    )
    parser.add_argument("--log-level", default="INFO", help="logging level (DEBUG, INFO, WARNING)")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    settings = ServerSettings(
        host=args.host, port=args.port, max_workers=args.max_workers,
        max_message_bytes=int(args.max_message_mb * 2**20),
    )
    return serve(settings)
