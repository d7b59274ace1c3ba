"""Rolling shutter on a sensor whose lasers fire one after another (VLP-16): each ray
sees a moving wall where it was at that ray's own firing time, with the firing
times and directions taken from the Velodyne documentation, not from the sensor
model."""

from __future__ import annotations

import numpy as np
import pytest

from simulate import load_sensor, scan_mesh
from tests.simulate.test_sensors import VLP16_ELEV

# VLP-16 user manual / ros-drivers rawdata.h: a firing sequence every 55.296 us, in which
# laser n (calibration laser_id) fires n * 2.304 us after the first.
CYCLE_S, LASER_STEP_S = 55.296e-6, 2.304e-6


def _vlp16_rays(ring: np.ndarray, column: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Firing time (s) and unit direction of each (ring, column) of a 10 Hz VLP-16 frame.

    Ring 0 is the highest beam. The ROS driver's head angle is 180 deg at the frame
    start and grows 360 deg per 0.1 s; its point (x, y) = (cos phi, -sin phi) cos(el)."""
    laser_of_ring = np.argsort(-np.asarray(VLP16_ELEV, float), kind="stable")
    laser = laser_of_ring[ring]
    t = column * CYCLE_S + laser * LASER_STEP_S
    phi = np.radians(180.0 + 3600.0 * t)
    el = np.radians(np.asarray(VLP16_ELEV, float)[laser])
    return t, np.c_[np.cos(el) * np.cos(phi), -np.cos(el) * np.sin(phi), np.sin(el)]


@pytest.mark.parametrize("speed", [30.0, -20.0])
def test_each_laser_sees_a_moving_wall_at_its_own_firing_time(speed):
    s = load_sensor("velodyne-vlp-16")
    T = s.frame_period
    x0 = 8.0
    wall = np.array([[x0, -1.5, -3.0], [x0, 1.5, -3.0], [x0, 1.5, 3.0], [x0, -1.5, 3.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    keys = np.stack([wall, wall + [speed * T, 0.0, 0.0]])
    scan = scan_mesh(s, keys, faces, times=[0.0, T], motion_tolerance_m=1e-5)
    assert len(scan) > 500 and set(scan.ring.tolist()) == set(range(16))
    t, d = _vlp16_rays(scan.ring, scan.column)
    # The ray meets the wall x = x0 + speed t at range (x0 + speed t) / d_x.
    hit = d * ((x0 + speed * t) / d[:, 0])[:, None]
    np.testing.assert_allclose(scan.points, hit, rtol=0, atol=5e-5)
    np.testing.assert_allclose(scan.time, t, rtol=0, atol=1e-12)
    # The lasers' delays matter here: the last laser fires 34.6 us after the first,
    # so the wall has moved by |speed| * 34.6 us (0.7-1 mm) in between.
    late = t - scan.column * CYCLE_S
    assert late.max() == pytest.approx(15 * LASER_STEP_S) and abs(speed) * late.max() > 10 * 5e-5
