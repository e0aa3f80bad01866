"""``genmos demo`` (the ``make demo`` target's command, ``genmos.cli demo``, with its own
in-process server) with few simulations: it runs a real simulated search over gRPC, prints one
line per step, a summary that agrees with the steps, the targets, and writes a real PNG picture."""

from __future__ import annotations

import re

import matplotlib.image as mpimg

from genmos.cli import main


def test_demo_command_searches_and_draws(tmp_path, capsys):
    png = tmp_path / "demo.png"
    assert main(["demo", "--num-sims", "15", "--seed", "1", "--out", str(png)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("GenMOS demo: scene two-tables, POUCT planner, occupancy prior, seed 1, server ")
    steps = [ln for ln in lines if re.match(r"step +\d+ ", ln)]
    assert steps and [int(ln.split()[1]) for ln in steps] == list(range(1, len(steps) + 1))
    confirmed = set()
    for ln in steps:
        if " FIND " in ln and "confirmed: none" not in ln:
            confirmed |= set(re.search(r"confirmed: ([\w, -]+?)\s+\(", ln).group(1).split(", "))
    (targets,) = [ln for ln in lines if ln.startswith("targets: ")]
    assert re.fullmatch(r"targets: \w+ at \([-\d., ]+\), \w+ at \([-\d., ]+\)", targets), targets
    (summary,) = [ln for ln in lines if ln.startswith("GenMOS demo on two-tables: POUCT, occupancy prior - ")]
    m = re.search(r"found (\d)/2 in (\d+) steps", summary)
    assert m and int(m.group(1)) == len(confirmed) and int(m.group(2)) == len(steps), (summary, confirmed)
    assert lines[-1] == f"picture: {png}"
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100 and img.std() > 0
