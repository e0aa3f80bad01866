"""The frustum is closed: ``near <= x <= far, |y| <= x tan(h/2), |z| <= x tan(v/2)`` (the camera
module's contract) holds with equality on each of its planes, and the next float outside each plane
is outside. Points on a plane are built from the same float products the inequalities compare."""

from __future__ import annotations

import numpy as np
import pytest

from genmos.errors import InvalidInputError
from genmos.octree.camera import FrustumCamera
from genmos.octree.occupancy import OccupancyOctree
from genmos.octree.priors import occupancy_prior
from genmos.octree.region import SearchRegion


@pytest.mark.parametrize("cam", [FrustumCamera(60.0, 1.0, 0.25, 2.0), FrustumCamera(90.0, 1.33, 0.5, 3.0)])
@pytest.mark.parametrize("scale", [1.0, 10.0])
def test_points_on_each_plane_are_inside_and_the_next_float_out_is_outside(cam, scale):
    near, far = cam.near * scale, cam.far * scale
    x = np.array([near, far, 0.5 * (near + far)])
    on, out = [], []
    for xi in x:  # the four side planes at three depths
        yh, zv = xi * cam.tan_h, xi * cam.tan_v
        for sy, sz in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            y, z = sy * yh, sz * zv
            on.append((xi, y, z))
            out.append((xi, np.nextafter(y, sy * np.inf) if sy else y, np.nextafter(z, sz * np.inf) if sz else z))
        on.append((xi, yh, zv))  # an edge of the pyramid: both side planes at once
    on += [(near, 0.0, 0.0), (far, 0.0, 0.0)]
    out += [(np.nextafter(near, -np.inf), 0.0, 0.0), (np.nextafter(far, np.inf), 0.0, 0.0)]
    assert cam.in_frustum_camera(np.array(on), scale=scale).all()
    assert not cam.in_frustum_camera(np.array(out), scale=scale).any()


def test_occupancy_prior_refuses_a_weight_naming_it():
    region = SearchRegion((0.0, 0.0, 0.5), (1.6, 1.6, 1.6), 8, 0.2)
    occ = OccupancyOctree(region)
    for w in (0.0, -2.5, float("nan")):
        with pytest.raises(InvalidInputError, match=f"occupancy prior weight must be > 0, got {w}"):
            occupancy_prior(region, occ, weight=w)
