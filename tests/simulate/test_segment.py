"""Person crops: ideal labels, ground removal, Euclidean clustering, plane fitting."""

import numpy as np
import pytest

from simulate.segment import SegmentConfig, crop_person, euclidean_clusters, fit_plane


def _person(gen, centre_xy, floor_z, n=150):
    """Points on a standing 1.75 m × 0.45 m column."""
    z = gen.uniform(floor_z, floor_z + 1.75, n)
    a = gen.uniform(0, 2 * np.pi, n)
    return np.stack([centre_xy[0] + 0.2 * np.cos(a), centre_xy[1] + 0.2 * np.sin(a), z], axis=1)


def _scene(seed=0, R=np.eye(3)):
    """Ground 5 m below a (possibly tilted) sensor, the subject at (15, 0), another person at (15, 3), a pole."""
    gen = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(12, 18, 0.15), np.arange(-2, 5, 0.15))
    ground = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, -5.0)], axis=1)
    ground[:, 2] += gen.normal(0, 0.01, len(ground))
    subject = _person(gen, (15.0, 0.0), -5.0)
    other = _person(gen, (15.0, 3.0), -5.0)
    pole = np.stack([np.full(40, 13.0), np.full(40, -1.8), np.linspace(-5, -1, 40)], axis=1)
    pts = np.concatenate([ground, subject, other, pole])
    labels = np.concatenate([np.full(len(ground), 1), np.zeros(len(subject), int), np.full(len(other), 2),
                             np.full(len(pole), 3)])
    up = R @ [0, 0, 1]
    return pts @ R.T, labels, (up, 5.0), R @ [15.0, 0.0, -4.0]


def test_ideal_crop_is_the_label():
    pts, labels, ground, expected = _scene()
    idx = crop_person(pts, labels, SegmentConfig(rule="ideal"), expected=expected, ground=ground,
                      gen=np.random.default_rng(0))
    np.testing.assert_array_equal(idx, np.flatnonzero(labels == 0))


def test_cluster_crop_removes_ground_and_keeps_the_nearest_person():
    pts, labels, ground, expected = _scene()
    cfg = SegmentConfig(rule="cluster", ground_threshold=0.15, tolerance=0.4)
    idx = crop_person(pts, labels, cfg, expected=expected, ground=ground, gen=np.random.default_rng(0))
    # Analytically: every subject point higher than the threshold above the ground, nothing else.
    want = np.flatnonzero((labels == 0) & (pts[:, 2] > -5.0 + 0.15))
    np.testing.assert_array_equal(np.sort(idx), want)
    near_other = np.array([15.0, 2.8, -4.0])
    idx2 = crop_person(pts, labels, cfg, expected=near_other, ground=ground, gen=np.random.default_rng(0))
    assert set(labels[idx2]) == {2}
    # Nothing near the expected position: an empty crop rather than a wrong one.
    far = np.array([25.0, -10.0, -4.0])
    assert len(crop_person(pts, labels, cfg, expected=far, ground=ground, gen=np.random.default_rng(0))) == 0


def test_plane_fit_mode_on_a_tilted_sensor_matches_the_known_plane():
    t = np.radians(9.0)
    R = np.array([[np.cos(t), 0, -np.sin(t)], [0, 1, 0], [np.sin(t), 0, np.cos(t)]])
    pts, labels, ground, expected = _scene(seed=1, R=R)
    known = SegmentConfig(rule="cluster", ground="height", ground_threshold=0.15)
    fitted = SegmentConfig(rule="cluster", ground="plane", ground_threshold=0.15)
    # The fit is only told "roughly up": the level sensor's z axis, 9° off.
    a = crop_person(pts, labels, known, expected=expected, ground=ground, gen=np.random.default_rng(0))
    b = crop_person(pts, labels, fitted, expected=expected, ground=(np.array([0, 0, 1.0]), 0.0),
                    gen=np.random.default_rng(0))
    assert set(labels[b]) == {0}
    assert len(set(a) ^ set(b)) <= 3   # the fitted plane is off by the ground noise only


def test_fit_plane_with_outliers():
    gen = np.random.default_rng(4)
    n_true = np.array([0.1, -0.05, 1.0])
    n_true /= np.linalg.norm(n_true)
    xy = gen.uniform(-10, 10, (500, 2))
    z = -(n_true[0] * xy[:, 0] + n_true[1] * xy[:, 1] + 3.0) / n_true[2]
    pts = np.concatenate([np.column_stack([xy, z + gen.normal(0, 0.005, 500)]),
                          gen.uniform(-10, 10, (200, 3))])
    n, d = fit_plane(pts, np.array([0, 0, 1.0]), gen, 200, 0.05, 30.0)
    assert np.degrees(np.arccos(min(1.0, n @ n_true))) < 0.2
    assert abs(d - 3.0) < 0.01
    assert fit_plane(pts[:2], np.array([0, 0, 1.0]), gen, 10, 0.05, 30.0) is None


def test_euclidean_clusters_match_brute_force_linkage():
    gen = np.random.default_rng(5)
    pts = gen.uniform(0, 4, (120, 3))
    tol = 0.45
    ids = euclidean_clusters(pts, tol)
    # Brute force: union-find over every pair closer than tol.
    parent = list(range(len(pts)))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            if np.linalg.norm(pts[i] - pts[j]) < tol:
                parent[find(i)] = find(j)
    roots = np.array([find(i) for i in range(len(pts))])
    same_ours = ids[:, None] == ids[None, :]
    same_ref = roots[:, None] == roots[None, :]
    np.testing.assert_array_equal(same_ours, same_ref)
    assert len(np.unique(ids)) > 3
    assert len(euclidean_clusters(np.zeros((0, 3)), tol)) == 0


@pytest.mark.parametrize("min_points", [1, 200])
def test_min_points(min_points):
    pts, labels, ground, expected = _scene()
    cfg = SegmentConfig(rule="cluster", min_points=min_points)
    idx = crop_person(pts, labels, cfg, expected=expected, ground=ground, gen=np.random.default_rng(0))
    assert (len(idx) > 0) == (min_points == 1)
