"""Scene loader: good files load, bad files fail naming the key and the YAML line."""

from pathlib import Path

import numpy as np
import pytest

from genmos.sim.scene import SceneError, load_scene, place_objects, shared_data_dir

REPO = Path(__file__).resolve().parents[2]
LAB121 = shared_data_dir() / "lab121"  # $GENMOS_DATA, default ../shared/data beside the repository

GOOD = """\
version: 1
name: t
region: {center: [0, 0, 0.5], size: [2, 2, 1]}
robot:
  start: {position: [-0.8, 0, 0.5]}
obstacles:
  - {name: table, min: [-0.3, -0.3, 0.0], max: [0.3, 0.3, 0.4]}
objects:
  - {id: a, size: 0.1, position: [0, 0, 0.45]}
  - {id: b, size: [0.2, 0.1, 0.1], positions: [[0.5, 0.5, 0.05], [0.6, 0.6, 0.05]]}
  - {id: c, size: 0.1, place: surface}
  - {id: d, size: 0.1, place: free}
"""


def test_good_scene_defaults_and_values():
    s = load_scene("t.yaml", text=GOOD)
    assert s.name == "t" and s.object_ids == ["a", "b", "c", "d"]
    assert s.camera.fov_deg == 60.0 and s.camera.far == 2.0
    assert (s.linear_speed, s.angular_speed, s.budget_s) == (1.0, 0.87, 180.0)
    assert np.allclose(s.reach_min, [-1, -1, 0]) and np.allclose(s.reach_max, [1, 1, 1])
    assert s.objects[1].size == (0.2, 0.1, 0.1)
    assert s.detector.true_positive == 0.9 and s.detector.occlusion is True


@pytest.mark.parametrize("path", ["two-tables.yaml", "small-room.yaml"])
def test_repo_scenes_load_and_place(path):
    s = load_scene(REPO / "scenes" / path)
    pos = place_objects(s, seed=7, trial=1)
    assert set(pos) == set(s.object_ids)
    bmin, bmax = s.obstacle_arrays()
    for ob in s.objects:
        c, h = pos[ob.id], np.asarray(ob.size) / 2
        assert np.all(c - h >= s.region_min - 1e-9) and np.all(c + h <= s.region_max + 1e-9)
        overlap = ((c - h < bmax - 1e-6) & (c + h > bmin + 1e-6)).all(axis=1)
        assert not overlap.any(), ob.id


def test_placement_is_seeded_and_rests_on_a_surface():
    s = load_scene("t.yaml", text=GOOD)
    p1, p2, p3 = place_objects(s, 3), place_objects(s, 3), place_objects(s, 4)
    assert all(np.array_equal(p1[k], p2[k]) for k in p1)
    assert not np.array_equal(p1["c"], p3["c"])
    for seed in range(20):
        z = place_objects(s, seed)["c"][2]
        assert np.isclose(z, 0.05) or np.isclose(z, 0.45)  # floor or table top (+ half size)
    assert np.allclose(place_objects(s, 0, trial=3)["b"], [0.6, 0.6, 0.05])  # k mod len


def _err(text: str) -> str:
    with pytest.raises(SceneError) as e:
        load_scene("bad.yaml", text=text)
    return str(e.value)


def test_unknown_key_names_key_and_line():
    msg = _err(GOOD.replace("  start: {position: [-0.8, 0, 0.5]}", "  start: {position: [-0.8, 0, 0.5]}\n  wheels: 4"))
    assert "bad.yaml:6:" in msg and "robot.wheels" in msg and "unknown key" in msg


def test_bad_value_names_key_and_line():
    msg = _err(GOOD.replace("size: [0.2, 0.1, 0.1]", "size: [0.2, -0.1, 0.1]"))
    assert "bad.yaml:10:" in msg and "objects[1].size[1]" in msg
    msg = _err(GOOD.replace("max: [0.3, 0.3, 0.4]", "max: [0.3, -0.5, 0.4]"))
    assert "bad.yaml:7:" in msg and "obstacles[0].max" in msg


def test_other_errors():
    assert "version" in _err(GOOD.replace("version: 1", "version: 2"))
    assert "exactly one of" in _err(GOOD.replace("position: [0, 0, 0.45]", "place: surface, position: [0, 0, 0.45]"))
    assert "objects[2].place" in _err(GOOD.replace("place: surface", "place: ceiling"))
    assert "missing required key 'region'" in _err(GOOD.replace("region: {center: [0, 0, 0.5], size: [2, 2, 1]}\n", ""))
    assert "duplicate" in _err(GOOD.replace("id: b", "id: a"))
    assert "detector.true_positive" in _err(GOOD + "detector: {true_positive: 1.5}\n")
    assert "environment_cloud" in _err(GOOD + "environment_cloud: nope.npy\n")
    assert "not valid YAML" in _err("version: 1\nregion: [1, 2\n")


def test_environment_cloud_relative_to_file(tmp_path):
    pts = np.random.default_rng(0).random((50, 3)).astype(np.float32)
    np.save(tmp_path / "pts.npy", pts)
    (tmp_path / "s.yaml").write_text(GOOD + "environment_cloud: pts.npy\n")
    s = load_scene(tmp_path / "s.yaml")
    assert s.environment_cloud.shape == (50, 3) and s.environment_cloud.dtype == np.float32


def test_lab121_scene():
    if not (LAB121 / "scene.yaml").exists():
        pytest.skip(f"lab121 data not present at {LAB121}")
    s = load_scene(LAB121 / "scene.yaml")
    assert s.environment_cloud.shape[1] == 3 and len(s.environment_cloud) > 1000
    assert np.allclose(place_objects(s, 0, trial=31)["book"], s.objects[0].positions[1])


def test_duplicate_key_names_key_and_line():
    msg = _err(GOOD.replace("name: t\n", "name: t\nname: u\n"))
    assert "bad.yaml:3:" in msg and "name: duplicate key" in msg
    msg = _err(GOOD.replace("{id: a, size: 0.1,", "{id: a, size: 0.1, size: 0.2,"))
    assert "bad.yaml:9:" in msg and "objects[0].size: duplicate key" in msg


def test_obstacles_must_be_a_list():
    assert "obstacles: must be a list" in _err(GOOD.replace(
        "obstacles:\n  - {name: table, min: [-0.3, -0.3, 0.0], max: [0.3, 0.3, 0.4]}\n", "obstacles: {}\n"))


def test_fixed_position_outside_region_names_key_and_line():
    msg = _err(GOOD.replace("position: [0, 0, 0.45]", "position: [0, 0, 1.45]"))
    assert "bad.yaml:9:" in msg and "objects[0].position" in msg and "outside the search region" in msg
    msg = _err(GOOD.replace("[0.6, 0.6, 0.05]", "[0.6, 3.0, 0.05]"))
    assert "bad.yaml:10:" in msg and "objects[1].positions[1]" in msg


def test_environment_cloud_without_finite_points_is_an_error(tmp_path):
    np.save(tmp_path / "nan.npy", np.full((5, 3), np.nan, dtype=np.float32))
    (tmp_path / "s.yaml").write_text(GOOD + "environment_cloud: nan.npy\n")
    with pytest.raises(SceneError, match=r"s\.yaml:13: environment_cloud: .*no finite points"):
        load_scene(tmp_path / "s.yaml")


@pytest.mark.parametrize("ext", ["ply", "pcd"])
def test_environment_cloud_ply_and_pcd(tmp_path, ext):
    o3d = pytest.importorskip("open3d")
    pts = np.random.default_rng(1).random((40, 3))
    sub = tmp_path / "maps"
    sub.mkdir()
    o3d.io.write_point_cloud(str(sub / f"m.{ext}"), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)))
    (tmp_path / "s.yaml").write_text(GOOD + f"environment_cloud: maps/m.{ext}\n")
    s = load_scene(tmp_path / "s.yaml")
    assert s.environment_cloud.dtype == np.float32 and np.allclose(s.environment_cloud, pts, atol=1e-6)
    assert s.environment_cloud_path == sub / f"m.{ext}"


@pytest.mark.parametrize("place", ["free", "surface"])
def test_random_placement_avoids_environment_cloud(place):
    # a dense map fills the half x < 0 of the region: a drawn target must sit in the free half
    text = GOOD.replace("obstacles:\n  - {name: table, min: [-0.3, -0.3, 0.0], max: [0.3, 0.3, 0.4]}\n", "")
    text = text.replace("  - {id: a, size: 0.1, position: [0, 0, 0.45]}\n", "").replace(
        "  - {id: b, size: [0.2, 0.1, 0.1], positions: [[0.5, 0.5, 0.05], [0.6, 0.6, 0.05]]}\n", "")
    s = load_scene("t.yaml", text=text)
    g = np.arange(0.01, 1.0, 0.04)
    xs, ys, zs = np.meshgrid(-g, g * 2 - 1, g, indexing="ij")
    object.__setattr__(s, "environment_cloud", np.column_stack([xs.ravel(), ys.ravel(), zs.ravel()]).astype(np.float32))
    for seed in range(10):
        pos = place_objects(s, seed)
        for oid in ("c", "d"):
            assert pos[oid][0] - 0.05 >= -0.01 - 1e-9, (seed, oid, pos[oid])
