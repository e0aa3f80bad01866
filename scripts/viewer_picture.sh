#!/bin/bash
# Picture of Rerun's native viewer on a recording, on a machine without a display or GPU:
# the viewer of the installed rerun-sdk under Xvfb, drawing with Vulkan on Mesa's lavapipe (CPU).
# Needs (Debian): apt-get install xvfb xdotool mesa-vulkan-drivers libvulkan1
# Usage: scripts/viewer_picture.sh FILE.rrd OUT.png   (a few minutes on a CPU-only machine)
set -euo pipefail
rrd=$1
out=$2
here=$(cd "$(dirname "$0")/.." && pwd)
rerun="$here/.venv/bin/rerun"
display=:97
export XDG_RUNTIME_DIR
XDG_RUNTIME_DIR=$(mktemp -d)
Xvfb "$display" -screen 0 1600x1000x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill $xvfb; rm -rf "$XDG_RUNTIME_DIR"' EXIT
sleep 2
DISPLAY=$display xdotool mousemove 1599 999  # no hover tooltip in the picture
raw="$out.raw.png"
DISPLAY=$display "$rerun" "$rrd" --renderer vulkan --window-size 1600x900 --port 9877 --screenshot-to "$raw"
# the viewer renders at scale 2: halve it
"$here/.venv/bin/python" -c "
import sys
from PIL import Image
im = Image.open(sys.argv[1]); im.resize((im.width // 2, im.height // 2), Image.LANCZOS).save(sys.argv[2], optimize=True)
" "$raw" "$out"
rm -f "$raw"
echo "$out"
