"""The compiled per-frame helpers (simulate/_cast.c: perturb, mix, refine, keyframe_scan, interpolate)
give the same bits as the numpy path (simulate.noise.perturb_directions, mix_footprint,
Scanner._refine, raycast.Keyframes), which a build without a C compiler uses; a scan is
identical either way."""

from __future__ import annotations

import numpy as np
import pytest

import simulate.scan as scan_mod
from simulate import load_sensor, raycast
from simulate import noise as nz
from simulate.scan import Scanner
from tests.fixtures.mannequin import Mannequin

_cast = pytest.importorskip("simulate._cast")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("subrays", [2, 7, 9])
def test_perturb_matches_numpy(subrays):
    rng = np.random.default_rng(subrays)
    dirs = _unit(rng.normal(size=(400, 3)) * [1.0, 1.0, 0.4])
    dirs = dirs[np.abs(dirs[:, 2]) < 0.9]
    offsets, _ = nz.footprint_offsets(nz.NoiseConfig(divergence_rad=0.01, subrays=subrays))
    tu, tv = np.tan(offsets[:, 0]), np.tan(offsets[:, 1])
    out = np.empty((len(dirs) * subrays, 3))
    assert _cast.perturb(dirs, tu, tv, 1.0 / np.sqrt(1.0 + tu * tu + tv * tv), out)
    expected = nz.perturb_directions(dirs, offsets)
    assert np.array_equal(out, expected)


def test_perturb_declines_near_the_vertical():
    dirs = _unit(np.array([[1.0, 0.0, 0.1], [0.1, 0.0, 1.0]]))
    s = np.ones(3)
    out = np.full((6, 3), 7.0)
    assert not _cast.perturb(dirs, s, s, s, out)
    assert (out == 7.0).all()


def _numpy_mix(dist, power, label, tri, weights, mix_distance, s):
    """Beams with a sub-ray on a mesh mixed by noise.mix_footprint, the others empty."""
    n = len(dist) // s
    seen = (label.reshape(n, s) >= 0).any(axis=1)
    d, p, lab, pick, edge = nz.mix_footprint(dist.reshape(n, s)[seen], power.reshape(n, s)[seen],
                                             label.reshape(n, s)[seen], weights, mix_distance)
    out = [np.full(n, np.inf), np.zeros(n), np.full(n, -1, np.int64), np.zeros(n, np.int64), np.zeros(n, bool)]
    out[0][seen], out[1][seen], out[2][seen], out[4][seen] = d, p, lab, edge
    out[3][seen] = tri.reshape(n, s)[seen, pick]
    return out


@pytest.mark.parametrize("s", [3, 7])
def test_mix_matches_numpy(s):
    rng = np.random.default_rng(s)
    n = 3000
    # Ranges on a coarse grid (ties, clusters at the mix distance), misses, three meshes.
    dist = np.round(rng.uniform(10.0, 12.0, n * s) / 0.1) * 0.1
    label = rng.integers(0, 3, n * s)
    miss = rng.random(n * s) < 0.4
    miss[: 50 * s] = True                       # beams without any return
    dist[miss], label[miss] = np.inf, -1
    power = np.where(miss, 0.0, rng.uniform(0.0, 1e-3, n * s))
    power[rng.random(n * s) < 0.05] = 0.0       # grazing hits
    tri = rng.integers(0, 10_000, n * s)
    weights = nz.footprint_offsets(nz.NoiseConfig(divergence_rad=0.005, subrays=s))[1]
    got = [np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, bool)]
    _cast.mix(dist, power, label, tri, weights, 0.3, *got)
    for a, b in zip(got, _numpy_mix(dist, power, label, tri, weights, 0.3, s)):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def _scans(sensor_name: str, scene: str, noise) -> list:
    """Four frames of the body alone, with a static ground, or with a ground and another
    person (a deformable extra mesh), in float32 keyframes as the dataset skins them."""
    sensor = load_sensor(sensor_name)
    man = Mannequin()
    # Just above the feet: the culled rays see the ground inside the body's box.
    z = float(man.vertices(0.0)[:, 2].min()) + 0.05
    ground = (np.array([[-40, -40, z], [40, -40, z], [40, 40, z], [-40, 40, z]], np.float32),
              np.array([[0, 1, 2], [0, 2, 3]], np.int32))
    frames, other = [], []
    for k in range(4):
        v = man.vertices(0.5 * k) + [10.0 + 3 * k, 2.0 * k - 3.0, 0.0]
        frames.append(np.stack([v, v + [0.1, 0.05, 0.0]]).astype(np.float32))
        other.append(np.stack([v + [-1.0, 0.3, 0.0], v + [-1.0, 0.4, 0.0]]).astype(np.float32))
    times = [0.0, sensor.frame_period]
    extras = {"alone": None, "ground": [ground],
              "others": [ground, (np.zeros((2, len(frames[0][0]), 3)), man.faces, 0.3)]}[scene]
    sc = Scanner(man.faces, len(frames[0][0]), extras)
    return [sc.scan(sensor, f, noise=noise, seed=k, times=times,
                    extra_vertices=[other[k]] if scene == "others" else None) for k, f in enumerate(frames)]


def _plain(monkeypatch) -> None:
    """The numpy paths only, as a build without the compiled helper runs."""
    monkeypatch.setattr(scan_mod, "_compiled", None)
    monkeypatch.setattr(raycast, "_compiled", None)


def _assert_same_scans(compiled: list, plain: list) -> None:
    for a, b in zip(compiled, plain):
        for f in ("points", "ring", "column", "time", "range", "intensity", "label", "part", "boundary"):
            x, y = getattr(a, f), getattr(b, f)
            assert x.dtype == y.dtype and np.array_equal(x, y), f


@pytest.mark.parametrize("sensor_name, scene", [("ouster-os1-128", "alone"), ("velodyne-hdl-64e", "alone"),
                                                ("ouster-os1-128", "ground"), ("velodyne-hdl-64e", "others")])
def test_scan_identical_without_the_helper(sensor_name, scene, monkeypatch):
    compiled = _scans(sensor_name, scene, True)
    _plain(monkeypatch)
    plain = _scans(sensor_name, scene, True)
    extras = {"alone": 0, "ground": 1, "others": 2}[scene]
    assert sum(len(s) for s in compiled) > 100 and any(s.boundary.any() for s in compiled)
    assert scene == "alone" or any((s.label == extras).any() for s in compiled)
    assert any(len(np.unique(s.range)) > 10 for s in compiled)
    _assert_same_scans(compiled, plain)


@pytest.mark.parametrize("noise", [None, {"intensity_sigma": 0.05, "drop_rate": 0.2}, {"quantize": False},
                                   {"rated_snr": 0.0, "range_sigma_snr": [], "range_sigma_m": 0.0}, {"max_range_sigma_m": 1e-4},
                                   {"laser_bias_sigma_m": 0.02, "range_sigma_snr": []}])
def test_noise_settings_identical_without_the_helper(noise, monkeypatch):
    """The compiled noise model (simulate.scan._noise_compiled) and the end of a scan against
    numpy for each branch: no noise, flat intensity noise and drops, no quantisation, no SNR
    and no range noise, sigma capped, a flat sigma with laser biases."""
    sensor = load_sensor("ouster-os1-128")
    if noise is not None:
        cfg = nz.resolve_noise(sensor, noise)
        assert scan_mod._noise_paths_agree(cfg, scan_mod._footprint(cfg), sensor)
    compiled = _scans("ouster-os1-128", "ground", noise)
    _plain(monkeypatch)
    plain = _scans("ouster-os1-128", "ground", noise)
    assert sum(len(s) for s in compiled) > 100
    _assert_same_scans(compiled, plain)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_speed_bounds_are_upper_bounds(dtype):
    """The tight bound within 2e-4 of the exact speed, the coarse one (per-coordinate
    maxima) within sqrt(3); both NaN for a non-finite vertex."""
    from simulate.raycast import Keyframes

    rng = np.random.default_rng(3)
    v = rng.normal(size=(4, 501, 3)).astype(dtype)
    times = np.array([0.0, 0.03, 0.05, 0.1])
    keys = Keyframes(v, times)
    steps = np.linalg.norm(np.diff(v.astype(np.float64), axis=0), axis=2).max(axis=1)
    exact = float((steps / np.diff(times)).max())
    assert keys.max_speed() <= keys.speed_bound(tight=True) <= exact * (1.0 + 2e-4)
    assert keys.max_speed() <= keys.speed_bound() <= exact * np.sqrt(3.0) * (1.0 + 2e-4)
    v[2, 7, 1] = np.nan
    assert np.isnan(Keyframes(v, times).speed_bound()) and np.isnan(Keyframes(v, times).speed_bound(tight=True))


@pytest.mark.parametrize("keyframes", [1, 2, 3])
def test_keyframe_scan_matches_numpy(keyframes, monkeypatch):
    """Keyframes' box and speed bounds from the compiled passes, against numpy's min/max, its
    per-coordinate maxima of the deltas and max_step2 of them; the vertex buffer written
    by interpolate against numpy's float32 steps (a non-finite vertex: a box that is not finite)."""
    rng = np.random.default_rng(5)
    v = (rng.normal(size=(keyframes, 1003, 3)) * [1.0, 30.0, 0.01]).astype(np.float32)
    v[-1, 11] = v[0, 11]                            # a vertex that stands still
    times = np.array([0.0, 0.04, 0.1])[:keyframes]
    compiled = raycast.Keyframes(v, times)
    assert compiled._steps is not None and compiled._deltas is None
    monkeypatch.setattr(raycast, "_compiled", None)
    plain = raycast.Keyframes(v, times)
    assert compiled.deltas.dtype == plain.deltas.dtype and np.array_equal(compiled.deltas, plain.deltas)
    for a, b in zip(compiled.box(), plain.box()):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    monkeypatch.undo()
    deltas = v[1:] - v[:-1]
    coarse = [sum(float(m) ** 2 for m in np.abs(d).max(axis=0)) for d in deltas]
    assert compiled._steps == coarse
    assert _cast.keyframe_steps(v) == _cast.max_step2(deltas)
    for j in range(keyframes - 1):
        for w in (0.37, 1.0, 1e-9):
            got, want = np.empty((1003, 3), np.float32), np.empty((1003, 3), np.float32)
            compiled.write(j, w, got)
            plain.write(j, w, want)
            assert got.tobytes() == want.tobytes()
    for bad in (np.nan, np.inf):
        w = v.copy()
        w[-1, 500, 2] = bad
        keys = raycast.Keyframes(w, times)
        assert not np.isfinite(np.concatenate(keys.box())).all()
        assert keyframes == 1 or np.isnan(keys.speed_bound())


def test_a_loose_coarse_bound_falls_back_to_the_tight_one():
    """Three vertices each moving along one axis: the coarse speed bound is sqrt(3) times the
    exact speed. With a tolerance between the two, the frame is still cast in one bin, at
    the time time_bins gives for the exact speed."""
    from simulate.embree import Scene

    a = 0.2     # metres per segment along one axis
    v0 = np.array([[0.0, 0.0, 10.0], [1.0, 0.0, 10.0], [0.0, 1.0, 10.0]], np.float32)
    v = np.stack([v0, v0 + np.diag([a, a, a]).astype(np.float32)])
    keys = raycast.Keyframes(v, np.array([0.0, 1.0]))
    scene = Scene(compact=True)
    gid = scene.add_mesh(v0, np.array([[0, 1, 2]]), dynamic=True)
    times = np.array([0.2, 0.5, 0.8])
    span, tol = 0.6, 0.6 * a * 1.3 / 2      # span * exact <= 2 tol < span * coarse
    assert span * keys.speed_bound() > 2 * tol >= span * keys.speed_bound(tight=True)
    dirs = np.tile([[0.0, 0.0, 1.0]], (3, 1))
    want_bins, want_mids = raycast.time_bins(times, keys.max_speed(), tol)

    def slow_path():
        raise AssertionError("the tight bound settles this frame without time_bins")
    keys.max_speed = slow_path
    hits, bins, mids = raycast.cast_rolling(scene, [(gid, keys)], np.zeros((3, 3)) + 0.1, dirs, times,
                                            0.0, 100.0, tol)
    assert np.array_equal(bins, want_bins) and np.array_equal(mids, want_mids) and len(mids) == 1
    assert np.isfinite(hits.dist).all()


@pytest.mark.parametrize("sensor_name, window", [("ouster-os1-128", None), ("velodyne-hdl-64e", None),
                                                 ("velodyne-vlp-16", None), ("ouster-os1-128", (900, 120)),
                                                 ("ouster-os1-128", (200, 700))])
def test_culled_rays_identical_without_the_helper(sensor_name, window, monkeypatch):
    """Culled rays (window, spin_azimuth, spin_rays) and a whole frame's, with beam origins
    off the axis (Ouster) and on it (Velodyne)."""
    import dataclasses

    sensor = load_sensor(sensor_name)
    if window is not None:
        sensor = dataclasses.replace(sensor, column_window=window)
    rng = np.random.default_rng(11)
    boxes = []
    for _ in range(60):
        bearing, r = rng.uniform(-np.pi, np.pi), rng.uniform(3.0, 30.0)
        centre = np.array([r * np.cos(bearing), r * np.sin(bearing), rng.uniform(-6.0, 1.0)])
        half = rng.uniform(0.2, 1.5, 3)
        boxes.append((centre - half, centre + half))

    def rays():
        culled = [raycast.culled_rays(sensor, lo, hi, 0, extra_margin=0.003) for lo, hi in boxes]
        return culled + [raycast.frame_rays(sensor)]

    compiled = rays()
    monkeypatch.setattr(raycast, "_compiled", None)
    plain = rays()
    assert sum(len(r) for r in compiled) > 1000
    for a, b in zip(compiled, plain):
        for f in ("origins", "dirs", "beam", "column", "time"):
            x, y = getattr(a, f), getattr(b, f)
            assert x.dtype == y.dtype and np.array_equal(x, y), f
