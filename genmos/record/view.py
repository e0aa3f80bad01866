"""``genmos view FILE.rrd ...``: open recordings in Rerun's viewer, or say how to when there is no display.

With a display the native viewer of the installed ``rerun-sdk`` opens the files
(several files with their own recordings open side by side). Without one it
prints how to look at them: on another machine, or in a browser through
Rerun's web viewer served from this machine (``--web``, which needs no
internet: the viewer ships in the package; it listens on loopback, ports 9090
and 9876). ``--summary`` prints what each recording holds (read back with
Rerun's reader) instead.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from genmos.errors import InvalidInputError

WEB_PORT = 9090


def rerun_executable() -> str | None:
    """The ``rerun`` command of the installed package (next to this Python), else one on PATH."""
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.is_file() else shutil.which("rerun")


def has_display() -> bool:
    """A screen the native viewer can open a window on (X11 or Wayland on Linux; always elsewhere)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def how_to_open(files: list[Path]) -> str:
    names = " ".join(str(f) for f in files)
    return "\n".join([
        "genmos view: no display here (DISPLAY and WAYLAND_DISPLAY are unset), so no viewer window can open.",
        "To look at the recording:",
        (f"  - on a machine with a display: `genmos view {names}`, or `rerun {names}` "
         "(pip install rerun-sdk==0.41.0)"),
        f"  - in a browser, served from here: `genmos view --web {names}`, then open http://localhost:{WEB_PORT}",
        f"    (from another machine: ssh -L {WEB_PORT}:localhost:{WEB_PORT} -L 9876:localhost:9876 THIS_HOST)",
        f"  - as text: `genmos view --summary {names}`",
    ])


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", type=Path, metavar="FILE.rrd", help="recordings to open")
    p.add_argument("--web", action="store_true",
                   help=f"serve Rerun's web viewer with the files on http://localhost:{WEB_PORT}, loopback only "
                        "(Ctrl-C stops)")
    p.add_argument("--summary", action="store_true", help="print what each recording holds, open nothing")


def run(args: argparse.Namespace) -> int:
    for f in args.files:
        if not f.is_file():
            raise InvalidInputError(f"{f}: no such recording file")
    if args.summary:
        from genmos.record.read import summary

        for f in args.files:
            print(summary(f))
        return 0
    exe = rerun_executable()
    if exe is None:
        raise InvalidInputError("the `rerun` command is not installed (pip install rerun-sdk==0.41.0)")
    files = [str(f) for f in args.files]
    if args.web:
        print(f"serving Rerun's web viewer on http://localhost:{WEB_PORT} (Ctrl-C stops)", flush=True)
        return subprocess.call([exe, "--bind", "127.0.0.1", "--web-viewer", "--web-viewer-port", str(WEB_PORT),
                                *files])
    if not has_display():
        print(how_to_open(args.files))
        return 0
    return subprocess.call([exe, *files])
