"""Volumetric observations from detections, and the alpha/beta belief update."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from genmos.errors import InvalidInputError, InvalidPoseError, UnknownObjectError
from genmos.octree import (
    Detection,
    FrustumCamera,
    OccupancyOctree,
    SearchRegion,
    VolumetricObservation,
    apply_observation,
    build_observations,
    uniform_prior,
)

CAM = FrustumCamera(fov_deg=60.0, aspect=1.0, near=0.2, far=2.0)
POSE = np.array([-0.5, 0.0, 1.2, 0, 0, 0, 1.0])


@pytest.fixture
def region():
    return SearchRegion((0.0, 0.0, 1.2), (3.2, 3.2, 2.4), 32, 0.1)


@pytest.fixture
def wall(region):
    occ = OccupancyOctree(region)
    yy, zz = np.meshgrid(np.arange(-1.5, 1.5, 0.02), np.arange(0.01, 2.39, 0.02))
    occ.insert_point_cloud(np.stack([np.full(yy.size, 1.0), yy.ravel(), zz.ravel()], axis=1))
    return occ


def as_set(keys):
    return {tuple(k) for k in keys}


def test_box_labels_overlapping_visible_voxels(region, wall):
    det = Detection("cup", box_center=(0.5, 0.0, 1.2), box_size=(0.2, 0.2, 0.2))
    obs = build_observations(region, wall, {"cup": CAM, "book": CAM}, POSE, [det])
    cup, book = obs["cup"], obs["book"]
    assert np.array_equal(cup.keys, book.keys)  # same camera: same visible voxels
    # box spans world [0.4, 0.6] x [-0.1, 0.1] x [1.1, 1.3]: grid 20-21 x 15-16 x 15-16
    labeled = as_set(cup.keys[cup.labeled])
    assert labeled == {(i, j, k) for i in (20, 21) for j in (15, 16) for k in (15, 16)}
    assert cup.num_labeled == 8 and book.num_labeled == 0
    assert cup.num_visible + cup.occluded.shape[0] == CAM.frustum_keys(region, POSE).shape[0]


def test_box_behind_wall_is_labeled_as_seen(region, wall):
    # The occupancy calls the box's voxels occluded, but a box detection proves a line of sight
    # to it (a partly hidden object): its frustum voxels are labeled and leave the occluded set.
    det = Detection("cup", box_center=(1.4, 0.0, 1.2), box_size=(0.2, 0.2, 0.2))
    hidden = build_observations(region, wall, {"cup": CAM}, POSE, [])["cup"]
    box_keys = {(i, j, k) for i in (29, 30) for j in (15, 16) for k in (15, 16)}
    assert as_set(hidden.occluded) >= box_keys
    obs = build_observations(region, wall, {"cup": CAM}, POSE, [det])["cup"]
    assert obs.num_labeled == 8
    assert as_set(obs.keys[obs.labeled]) == box_keys
    assert not (as_set(obs.occluded) & box_keys)
    assert as_set(obs.occluded) == as_set(hidden.occluded) - box_keys
    # the free visible voxels are the same as without the detection
    assert as_set(obs.keys[~obs.labeled]) == as_set(hidden.keys)
    # a label-only detection labels only what is visible
    lo = build_observations(region, wall, {"cup": CAM}, POSE, [Detection("cup")])["cup"]
    assert lo.num_labeled == hidden.num_visible and not (as_set(lo.keys) & box_keys)
    # without occlusion the same box is labeled among the visible voxels
    obs2 = build_observations(region, wall, {"cup": CAM}, POSE, [det], occlusion=False)["cup"]
    assert obs2.num_labeled == 8


def test_rotated_box_overlap(region):
    # a long thin box yawed by 45 deg: labeled cells follow the diagonal
    q = Rotation.from_euler("z", 45, degrees=True).as_quat()
    det = Detection(
        "cup", box_center=(0.55, 0.05, 1.25), box_quat=tuple(q), box_size=(0.6, 0.05, 0.05)
    )
    obs = build_observations(region, None, {"cup": CAM}, POSE, [det])["cup"]
    lab = obs.keys[obs.labeled]
    assert (21, 16, 16) in as_set(lab)  # the center cell
    d = lab[:, :2] - np.array([21, 16])
    assert np.all(np.abs(d[:, 0] - d[:, 1]) <= 1)  # near the diagonal i - j = const
    # off-diagonal corners
    assert (23, 14, 16) not in as_set(lab) and (19, 18, 16) not in as_set(lab)
    # the end cells along the diagonal are included
    assert (23, 18, 16) in as_set(lab) and (19, 14, 16) in as_set(lab)


def test_label_only_labels_every_visible_voxel(region, wall):
    obs = build_observations(region, wall, {"cup": CAM, "book": CAM}, POSE, [Detection("cup")])
    assert obs["cup"].labeled.all() and obs["cup"].num_labeled == obs["cup"].num_visible > 1000
    assert not obs["book"].labeled.any()


def test_distinct_cameras_give_distinct_fovs(region):
    narrow = FrustumCamera(fov_deg=30.0, aspect=1.0, near=0.2, far=1.0)
    obs = build_observations(region, None, {"cup": CAM, "book": narrow}, POSE, [])
    assert obs["book"].num_visible < obs["cup"].num_visible
    assert as_set(obs["book"].keys) <= as_set(obs["cup"].keys)


def test_apply_observation_alpha_beta(region, wall):
    b = uniform_prior(region)
    before = b.values(0).copy()
    det = Detection("cup", box_center=(0.5, 0.0, 1.2), box_size=(0.2, 0.2, 0.2))
    obs = build_observations(region, wall, {"cup": CAM}, POSE, [det])["cup"]
    apply_observation(b, obs, alpha=1e5, beta=0.1)
    v = b.values(0)
    k = obs.keys
    assert np.array_equal(
        v[k[obs.labeled, 0], k[obs.labeled, 1], k[obs.labeled, 2]], np.full(8, 1e5)
    )
    assert np.all(v[k[~obs.labeled, 0], k[~obs.labeled, 1], k[~obs.labeled, 2]] == 0.1)
    untouched = np.ones(v.shape, bool)
    untouched[k[:, 0], k[:, 1], k[:, 2]] = False
    # occluded and out-of-view voxels unchanged
    assert np.array_equal(v[untouched], before[untouched])
    ho = obs.occluded
    assert np.all(v[ho[:, 0], ho[:, 1], ho[:, 2]] == 1.0)
    assert b.prob(np.array([[20, 15, 15]]))[0] == pytest.approx(1e5 / b.normalizer)


def test_unknown_label_is_named_and_the_occupancy_is_untouched(region, wall):
    # build_observations only reads; the belief update (apply_observation) is separate, and
    # the agent-level "rejected without change" test is in tests/planner/test_planner_agent.py.
    occupied, version = wall.occupied.copy(), wall.version
    with pytest.raises(UnknownObjectError, match="ghost"):
        build_observations(region, wall, {"cup": CAM}, POSE, [Detection("cup"), Detection("ghost")])
    assert np.array_equal(wall.occupied, occupied) and wall.version == version


@pytest.mark.parametrize(
    "det",
    [
        Detection("cup", box_center=(0, 0, 1)),  # no size
        Detection("cup", box_center=(0, np.nan, 1), box_size=(0.1, 0.1, 0.1)),
        Detection("cup", box_center=(0, 0, 1), box_size=(0.1, -0.1, 0.1)),
        Detection("cup", box_size=(0.1, 0.1, 0.1)),  # size without center
        Detection("cup", score=1.5),
        Detection("", box_center=(0, 0, 1), box_size=(0.1, 0.1, 0.1)),
    ],
)
def test_malformed_detections(region, det):
    with pytest.raises(InvalidInputError):
        build_observations(region, None, {"cup": CAM, "": CAM}, POSE, [det])


def test_bad_pose_and_bad_alpha_beta(region):
    with pytest.raises(InvalidPoseError):
        build_observations(region, None, {"cup": CAM}, np.array([0, 0, 0, 0, 0, 0, 3.0]), [])
    with pytest.raises(InvalidPoseError):
        build_observations(
            region,
            None,
            {"cup": CAM},
            POSE,
            [
                Detection(
                    "cup", box_center=(0, 0, 1), box_quat=(0, 0, 0, 0), box_size=(0.1, 0.1, 0.1)
                )
            ],
        )
    b = uniform_prior(region)
    obs = VolumetricObservation(keys=np.array([[1, 1, 10]]), labeled=np.array([True]))
    for a, be in ((np.nan, 0.1), (1.0, -1.0), (np.inf, 1.0)):
        with pytest.raises(InvalidInputError):
            apply_observation(b, obs, a, be)
    assert b.normalizer == region.region_mask().sum()


@settings(max_examples=25, deadline=None)
@given(
    yaw=st.floats(-180, 180),
    pitch=st.floats(-60, 60),
    size=st.tuples(st.floats(0.03, 0.5), st.floats(0.03, 0.5), st.floats(0.03, 0.5)),
    offset=st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2)),
)
def test_rotated_box_labels_every_voxel_it_overlaps(yaw, pitch, size, offset):
    region = SearchRegion((0.0, 0.0, 1.2), (3.2, 3.2, 2.4), 32, 0.1)
    q = Rotation.from_euler("ZY", [yaw, pitch], degrees=True).as_quat()
    center = np.array([0.6, 0.0, 1.2]) + np.array(offset)
    det = Detection("cup", box_center=tuple(center), box_quat=tuple(q), box_size=size)
    obs = build_observations(region, None, {"cup": CAM}, POSE, [det])["cup"]
    labeled = as_set(obs.keys[obs.labeled])
    # points inside the box: their voxels must all be labeled (no false negatives)
    rng = np.random.default_rng(0)
    local = (rng.random((3000, 3)) - 0.5) * np.array(size)
    pts = Rotation.from_quat(q).apply(local) + center
    keys, inside = region.world_to_grid(pts)
    assert as_set(keys[inside]) & as_set(obs.keys) <= labeled
    # and labeled voxels are near the box: center within half a voxel diagonal of it
    lab = obs.keys[obs.labeled]
    centers_local = Rotation.from_quat(q).inv().apply(region.grid_to_world(lab) - center)
    excess = np.clip(np.abs(centers_local) - np.array(size) / 2, 0, None)
    assert np.all(np.linalg.norm(excess, axis=1) <= 0.1 * np.sqrt(3) / 2 + 1e-9)
