"""``genmos serve``: run the GenMOS gRPC server until SIGINT/SIGTERM.

``--record DIR`` writes one Rerun recording per agent into DIR; ``--view``
streams the same to a live Rerun viewer (``--view-url``, default the local
viewer's port 9876, which is spawned when a display is present and nothing
listens there yet). See ``genmos.record``.
"""

from __future__ import annotations

import argparse
import logging

from genmos.server.app import DEFAULT_MAX_MESSAGE_BYTES, ServerSettings, serve

log = logging.getLogger("genmos.server")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="bind address (default loopback)")
    parser.add_argument("--port", type=int, default=50051, help="port; 0 = any free port")
    parser.add_argument("--max-workers", type=int, default=16, help="RPC worker threads")
    parser.add_argument(
        "--max-message-mb", type=float, default=DEFAULT_MAX_MESSAGE_BYTES / 2**20,
        help="send/receive message limit, MiB (default 64)",
    )
    parser.add_argument("--log-level", default="INFO", help="logging level (DEBUG, INFO, WARNING)")
    parser.add_argument("--record", type=str, default=None, metavar="DIR",
                        help="write one Rerun recording (.rrd) per agent into DIR")
    parser.add_argument("--view", action="store_true", help="stream every agent's recording to a live Rerun viewer")
    parser.add_argument("--view-url", default=None, metavar="URL",
                        help="the viewer's gRPC URL for --view (default rerun+http://127.0.0.1:9876/proxy, "
                             "spawning a local viewer when a display is present)")


def _view_url(args: argparse.Namespace) -> str | None:
    """The URL to stream to (None without --view); spawns the local viewer when it can."""
    if not args.view:
        return None
    from genmos.record.recorder import DEFAULT_VIEW_URL
    from genmos.record.view import has_display, rerun_executable

    if args.view_url is not None:
        return args.view_url
    exe = rerun_executable()
    if has_display() and exe is not None:
        import rerun as rr

        rr.spawn(connect=False, executable_path=exe)  # reuses a viewer already listening on 9876
    else:
        log.warning("no display: streaming to %s; start a viewer there, e.g. `rerun --serve-web` and open "
                    "http://localhost:9090 in a browser", DEFAULT_VIEW_URL)
    return DEFAULT_VIEW_URL


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.view_url is not None and not args.view:
        args.view = True
    settings = ServerSettings(
        host=args.host, port=args.port, max_workers=args.max_workers,
        max_message_bytes=int(args.max_message_mb * 2**20),
        record_dir=args.record, view_url=_view_url(args),
    )
    return serve(settings)
