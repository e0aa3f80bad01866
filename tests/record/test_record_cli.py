"""``genmos sim --record``, ``genmos demo --record`` and ``genmos view`` from the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from genmos.cli import main
from genmos.record.read import read_rows

REPO = Path(__file__).resolve().parents[2]
SMALL = str(REPO / "scenes" / "small-room.yaml")


@pytest.fixture(scope="module")
def sim_recordings(tmp_path_factory):
    out = tmp_path_factory.mktemp("simrec")
    rc = main(["sim", "--scene", SMALL, "--planner", "greedy", "--trials", "2", "--seed", "3",
               "--max-steps", "8", "--record", str(out), "--quiet"])
    assert rc == 0
    return sorted(out.glob("*.rrd"))


def test_sim_record_writes_one_recording_per_trial_with_the_truth(sim_recordings):
    assert [p.name for p in sim_recordings] == ["sim-small-room-greedy-occupancy-3.rrd",
                                                "sim-small-room-greedy-occupancy-4.rrd"]
    for p in sim_recordings:
        rows = read_rows(p)
        assert {"truth/objects/cup", "truth/objects/toy", "world/belief/cup", "world/camera"} <= set(rows)
        assert all(r.get("step") is None for r in rows["truth/objects/cup"])  # static: the viewer toggles it


def test_view_without_a_display_says_how_to_open_it(sim_recordings, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert main(["view", str(sim_recordings[0])]) == 0
    out = capsys.readouterr().out
    assert "no display" in out and f"rerun {sim_recordings[0]}" in out and "genmos view --web" in out


def test_view_summary_lists_the_entities(sim_recordings, capsys):
    assert main(["view", "--summary", str(sim_recordings[0])]) == 0
    out = capsys.readouterr().out
    assert "world/belief/cup" in out and "truth/objects/toy" in out and "(static)" in out


def test_bad_inputs_give_a_message_not_a_traceback(tmp_path, capsys):
    assert main(["view", str(tmp_path / "missing.rrd")]) == 2
    assert "missing.rrd: no such recording file" in capsys.readouterr().err
    assert main(["sim", "--scene", SMALL, "--record", str(tmp_path), "--server", "127.0.0.1:1", "--quiet"]) == 2
    assert "--record needs the in-process server" in capsys.readouterr().err
    assert main(["demo", "--record", str(tmp_path), "--server", "127.0.0.1:1"]) == 2
    assert "--record needs the in-process server" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.rrd"))


def test_serve_view_without_a_display_streams_to_the_default_port_and_says_so(monkeypatch, caplog):
    import argparse

    from genmos.record.recorder import DEFAULT_VIEW_URL
    from genmos.server.main import _view_url, add_arguments

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert _view_url(parser.parse_args([])) is None
    with caplog.at_level("WARNING", logger="genmos.server"):
        assert _view_url(parser.parse_args(["--view"])) == DEFAULT_VIEW_URL
    assert "no display" in caplog.text and "rerun --serve-web" in caplog.text
    url = "rerun+http://10.0.0.5:9876/proxy"
    assert _view_url(parser.parse_args(["--view", "--view-url", url])) == url
