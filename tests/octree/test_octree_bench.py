"""`genmos bench octree --json` prints exactly the documented JSON shape."""

import json

import numpy as np

from genmos.bench.octree import SCENE_BOXES, scene_cloud
from genmos.cli import main


def test_bench_json_shape(capsys):
    assert main(["bench", "octree", "--json", "--sizes", "32", "--repeats", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["sizes"] and list(out["sizes"]) == ["32"]
    fig = out["sizes"]["32"]
    assert list(fig) == ["frustum_ms", "update_ms", "sample_us", "prior_ms", "cloud_100k_ms"]
    assert all(isinstance(v, float) and v > 0 for v in fig.values())


def test_scene_cloud_lies_on_the_boxes():
    pts = scene_cloud(5000, np.random.default_rng(0))
    assert pts.shape == (5000, 3) and pts.dtype == np.float32
    lo = np.array([b[1] for b in SCENE_BOXES])
    hi = np.array([b[2] for b in SCENE_BOXES])
    on_box = ((pts[:, None, :] >= lo - 1e-5) & (pts[:, None, :] <= hi + 1e-5)).all(axis=2)
    assert on_box.any(axis=1).all()
