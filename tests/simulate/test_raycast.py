"""Casting: exact against analytic scenes, culled == full frame, rolling shutter,
scenery labels and occlusion, the Embree binding and its refit."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from common.errors import InputError
from simulate import load_sensor, scan_mesh
from simulate.embree import INVALID_ID, Scene
from tests.fixtures.mannequin import Mannequin
from simulate.raycast import angular_box, frame_rays


def _quad(x0, x1, y0, y1, z):
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _moller_trumbore(o, d, tri, tnear=0.0, tfar=np.inf, all_hits=False):
    """Nearest hit distance in (tnear, tfar] of each ray (N) over triangles (F,3,3), plain
    numpy (all_hits: the (N,F) distances, inf where a triangle is missed)."""
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    p = np.cross(d[:, None], e2[None])
    det = np.einsum("fk,nfk->nf", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o[:, None] - tri[None, :, 0]
        u = np.einsum("nfk,nfk->nf", s, p) * inv
        q = np.cross(s, e1[None])
        v = np.einsum("nk,nfk->nf", d, q) * inv
        t = np.einsum("fk,nfk->nf", e2, q) * inv
    ok = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > tnear) & (t <= tfar)
    t = np.where(ok, t, np.inf)
    return t if all_hits else t.min(axis=1)


# ------------------------------------------------------------------ the Embree binding

def test_embree_matches_brute_force_and_refits():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.8)
    v = mesh.vertices + [6.0, 0.5, 0.2]
    rng = np.random.default_rng(3)
    d = np.c_[np.full(500, 6.0), rng.uniform(-0.5, 1.5, 500), rng.uniform(-0.8, 1.2, 500)]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.zeros((500, 3))
    scene = Scene()
    gid = scene.add_mesh(v, mesh.faces, dynamic=True)
    t, g, p = scene.intersect(o, d)
    ref = _moller_trumbore(o, d, v[mesh.faces])
    hit = np.isfinite(ref)
    assert 100 < hit.sum() < 450
    assert np.array_equal(np.isfinite(t), hit)
    assert np.allclose(t[hit], ref[hit], atol=1e-4)
    assert np.all(g[hit] == gid) and np.all(g[~hit] == INVALID_ID)
    # The hit triangle is the one brute force finds.
    tri_t = np.array([_moller_trumbore(o[i:i + 1], d[i:i + 1], v[mesh.faces[p[i:i + 1]]])[0] for i in np.flatnonzero(hit)])
    assert np.allclose(tri_t, ref[hit], atol=1e-4)
    # Refit after moving the mesh 1 m away along x: hits follow.
    scene.set_vertices(gid, v + [1.0, 0.0, 0.0])
    t2, _, _ = scene.intersect(o, d)
    ref2 = _moller_trumbore(o, d, (v + [1.0, 0.0, 0.0])[mesh.faces])
    assert np.array_equal(np.isfinite(t2), np.isfinite(ref2))
    assert np.allclose(t2[np.isfinite(ref2)], ref2[np.isfinite(ref2)], atol=1e-4)
    # Odd counts (partial packets), tnear/tfar limits and an empty batch.
    t3, _, _ = scene.intersect(o[:7], d[:7], 0.0, 1.0)
    assert np.all(np.isinf(t3))
    assert len(scene.intersect(o[:0], d[:0])[0]) == 0


def test_embree_batches_of_any_size_and_span_match_brute_force():
    """Partial packets, tnear/tfar and queries of changing size and span in a row: each
    result matches brute force and survives the later queries."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.8)
    v = mesh.vertices + [5.0, 0.0, 0.0]
    tri = v[mesh.faces]
    rng = np.random.default_rng(8)
    scene = Scene(compact=True)
    gid = scene.add_mesh(v, mesh.faces)
    kept = []
    # tfar = 5.0 cuts through the sphere, tnear = 5.0 starts inside it (back faces hit).
    for n, (tnear, tfar) in [(1, (0.0, np.inf)), (15, (0.0, 5.0)), (16, (5.0, np.inf)), (17, (0.0, np.inf)),
                             (40, (0.0, 5.0)), (33, (0.0, 5.0)), (300, (5.0, 9.0)), (17, (0.0, 5.0))]:
        o = rng.normal(0.0, 0.05, (n, 3))
        d = np.c_[np.full(n, 5.0), rng.uniform(-1.0, 1.0, (n, 2))]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        t, g, p = scene.intersect(o, d, tnear, tfar)
        assert t.dtype == np.float32 and g.dtype == np.uint32 and p.dtype == np.uint32 and len(t) == n
        every = _moller_trumbore(o, d, tri, all_hits=True)
        ref = _moller_trumbore(o, d, tri, tnear, tfar)
        # Rays with a triangle hit within 1 mm of tnear or tfar may go either way in float32.
        clear = ~np.any(np.isclose(every, tnear, atol=1e-3) | np.isclose(every, tfar, atol=1e-3), axis=1)
        hit = np.isfinite(ref)
        assert np.array_equal(np.isfinite(t)[clear], hit[clear])
        assert np.allclose(t[clear & hit], ref[clear & hit], atol=1e-4)
        got = np.isfinite(t)
        assert np.all(g[got] == gid) and np.all(g[~got] == INVALID_ID) and np.all(p[~got] == 0)
        assert np.allclose(every[got, p[got]], t[got], atol=1e-4)     # the hit triangle is the right one
        kept.append((t.copy(), g.copy(), p.copy(), t, g, p))
    for copies, *arrays in ((k[:3], *k[3:]) for k in kept):
        for a, b in zip(copies, arrays):
            assert np.array_equal(a, b)


# ------------------------------------------------------------------ analytic scenes

def test_plane_exact():
    s = load_sensor("velodyne-vlp-16")
    h = 1.8
    v, f = _quad(-300, 300, -300, 300, -h)
    scan = scan_mesh(s, v, f, cull=False)
    el = np.radians(np.array(s.beams.elevation_deg))
    # Every downward beam that reaches the plane within the maximum range returns, in every column.
    reach = (el < 0) & (h / np.sin(-np.minimum(el, -1e-9)) <= s.max_range_m)
    assert len(scan) == reach.sum() * s.columns
    assert np.allclose(scan.points[:, 2], -h, atol=1e-4)
    beam_el = np.arctan2(scan.points[:, 2], np.hypot(scan.points[:, 0], scan.points[:, 1]))
    ring_el = np.sort(el)[::-1][scan.ring]
    assert np.allclose(beam_el, ring_el, atol=1e-7)
    assert np.allclose(scan.range, h / np.sin(-ring_el), atol=1e-4)
    assert np.allclose(np.linalg.norm(scan.points, axis=1), scan.range, atol=1e-9)


def test_box_exact_with_beam_offsets():
    """OS1-128: beams start off-axis and ranges include the origin offset."""
    s = load_sensor("ouster-os1-128")
    lo, hi = np.array([7.0, -1.2, -1.5]), np.array([8.5, 0.9, 1.0])
    box = trimesh.creation.box(bounds=[lo, hi])
    scan = scan_mesh(s, box.vertices, box.faces)
    rays = frame_rays(s)
    L = s.lidar_to_sensor_matrix
    o = rays.origins @ L[:3, :3].T + L[:3, 3]
    d = rays.dirs @ L[:3, :3].T
    # Slab test, independently of the mesh.
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= tmin) & (tmin > 0)
    # Rays within 1 mm of an edge may go either way.
    p = o + tmin[:, None] * d
    edge = np.sum((np.abs(p - lo) < 1e-3) | (np.abs(p - hi) < 1e-3), axis=1) >= 2
    key = lambda ring, col: ring.astype(np.int64) * 4096 + col
    ours = dict(zip(key(scan.ring, scan.column), range(len(scan))))
    exp_keys = key(s.beam_arrays["ring"][rays.beam], rays.column)
    for i in np.flatnonzero(hit & ~edge):
        j = ours.pop(exp_keys[i])
        assert np.allclose(scan.points[j], p[i], atol=1e-4)
        assert scan.range[j] == pytest.approx(tmin[i] + s.beam_arrays["range_offset"][rays.beam[i]], abs=1e-4)
    leftover = [k for k in ours if k not in set(exp_keys[hit & edge])]
    assert leftover == []
    assert hit.sum() > 500


def test_sphere_exact():
    s = load_sensor("velodyne-hdl-64e")
    c, r = np.array([9.0, -2.0, -0.5]), 0.9
    sphere = trimesh.creation.icosphere(subdivisions=7, radius=r)
    scan = scan_mesh(s, sphere.vertices + c, sphere.faces)
    rays = frame_rays(s)
    o, d = rays.origins, rays.dirs
    oc = o - c
    b = np.einsum("ij,ij->i", oc, d)
    disc = b * b - (np.einsum("ij,ij->i", oc, oc) - r * r)
    t = -b - np.sqrt(np.maximum(disc, 0))
    # Facets lie inside the sphere by up to ~1.5e-5 m (subdivision 7); away from the rim
    # (cos(incidence) > 0.5) that stays below 1e-4 m along the ray.
    ahead = t > 0
    inside = (disc > (0.5 * r) ** 2) & ahead
    rim = (disc > 0) & ahead & ~inside
    key = lambda ring, col: ring.astype(np.int64) * 4096 + col
    got = dict(zip(key(scan.ring, scan.column), scan.range))
    exp = key(s.beam_arrays["ring"][rays.beam], rays.column)
    for i in np.flatnonzero(inside):
        assert got.pop(exp[i]) == pytest.approx(t[i], abs=1e-4)
    assert set(got) <= set(exp[rim])
    assert inside.sum() > 300


# ------------------------------------------------------------------ culling

@pytest.mark.parametrize("name", ["ouster-os1-128", "velodyne-hdl-64e", "waymo-top", "livox-avia",
                                  "velodyne-vlp-32c"])
def test_culled_equals_full_frame(name):
    s = load_sensor(name)
    man = Mannequin()
    # In front, behind (the frame's seam at azimuth 180 deg), to the side, and close.
    for phase, yaw, pos in [(0.3, 2.0, (12.0, 1.0, -1.6)), (1.2, 0.5, (-9.0, 0.3, -1.7)),
                            (2.0, -1.0, (0.5, 6.0, -1.0)), (0.0, 0.0, (1.2, 0.2, -0.9))]:
        if name == "livox-avia" and abs(np.arctan2(pos[1], pos[0])) > 0.5:
            continue                        # outside the Avia's +-35 deg field of view
        v = man.vertices(phase, yaw, pos)
        a = scan_mesh(s, v, man.faces)
        b = scan_mesh(s, v, man.faces, cull=False)
        assert len(b) > 0
        ka = np.lexsort((a.column, a.ring))
        kb = np.lexsort((b.column, b.ring))
        for field in ("points", "ring", "column", "time", "range", "intensity", "label"):
            assert np.array_equal(getattr(a, field)[ka], getattr(b, field)[kb]), (name, pos, field)


def test_angular_box_contains_every_corner_direction():
    rng = np.random.default_rng(0)
    for _ in range(200):
        lo = rng.uniform(-5, 5, 3)
        hi = lo + rng.uniform(0.05, 3, 3)
        a0, a1, e0, e1 = angular_box(lo, hi)
        pts = rng.uniform(lo, hi, (500, 3))
        el = np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1]))
        assert np.all(el >= e0 - 1e-12) and np.all(el <= e1 + 1e-12)
        if not np.isnan(a0):
            az = np.arctan2(pts[:, 1], pts[:, 0])
            rel = (az - a0) % (2 * np.pi)
            assert np.all(rel <= (a1 - a0) + 1e-12)


# ------------------------------------------------------------------ rolling shutter

@pytest.mark.parametrize("speed", [3.0, -2.0])
def test_rolling_shutter_moving_wall(speed):
    """A wall x = x0 + speed * t is seen where it was when each ray fired."""
    s = load_sensor("ouster-os1-64")
    v, f = _quad(0.0, 0.0, -40, 40, 0.0)
    v = np.array([[10.0, -40, -5], [10.0, 40, -5], [10.0, 40, 5], [10.0, -40, 5]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    T = s.frame_period
    keys = np.stack([v, v + [speed * T, 0, 0]])
    scan = scan_mesh(s, keys, f, times=[0.0, T], motion_tolerance_m=1e-4)
    assert len(scan) > 1000
    assert np.ptp(scan.time) > 0.03          # the wall spans many columns of the sweep
    assert np.allclose(scan.points[:, 0], 10.0 + speed * scan.time, atol=2e-4)
    # A static wall at the same place is seen at x = 10 whatever the time.
    static = scan_mesh(s, v, f)
    assert np.allclose(static.points[:, 0], 10.0, atol=1e-6)


def test_rolling_shutter_float32_keyframes_sliced_from_a_batch():
    """Keyframes as the dataset hands them over: float32, a frame's two columns of a
    vertex-major (V, T, 3) skinning batch. The wall is still seen where it was."""
    s = load_sensor("ouster-os1-64")
    v = np.array([[10.0, -40, -5], [10.0, 40, -5], [10.0, 40, 5], [10.0, -40, 5]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    T, speed = s.frame_period, 3.0
    batch = np.stack([v - [1.0, 0, 0], v, v + [speed * T, 0, 0], v + [5.0, 0, 0]], axis=1).astype(np.float32)
    keys = batch[:, 1:3].transpose(1, 0, 2)
    assert not keys.flags.c_contiguous
    scan = scan_mesh(s, keys, f, times=[0.0, T], motion_tolerance_m=1e-4)
    assert len(scan) > 1000
    assert np.allclose(scan.points[:, 0], 10.0 + speed * scan.time, atol=2e-4)
    same = scan_mesh(s, np.ascontiguousarray(keys), f, times=[0.0, T], motion_tolerance_m=1e-4)
    assert np.array_equal(scan.points, same.points)


def test_rolling_shutter_lateral_motion_of_a_box():
    s = load_sensor("velodyne-hdl-64e")
    box = trimesh.creation.box(bounds=[[8.0, -0.3, -1.5], [8.4, 0.3, 0.2]])
    T = s.frame_period
    speed = 20.0                             # fast, so the shift is visible per column
    keys = np.stack([box.vertices, box.vertices + [0, speed * T, 0]])
    scan = scan_mesh(s, keys, box.faces, times=[0.0, T], motion_tolerance_m=1e-4)
    front = np.abs(scan.points[:, 0] - 8.0) < 1e-3
    assert front.sum() > 50
    # Every front-face point lies within the box's y extent at its own firing time.
    y = scan.points[front, 1] - speed * scan.time[front]
    assert np.all(y >= -0.3 - 2e-4) and np.all(y <= 0.3 + 2e-4)
    # And the edges reached: the extreme columns touch the moving edges.
    assert y.min() < -0.25 and y.max() > 0.25


def test_keyframes_need_increasing_times():
    s = load_sensor("velodyne-vlp-16")
    box = trimesh.creation.box()
    keys = np.stack([box.vertices + [5, 0, 0]] * 2)
    with pytest.raises(InputError, match="times"):
        scan_mesh(s, keys, box.faces)
    with pytest.raises(InputError, match="times"):
        scan_mesh(s, keys, box.faces, times=[0.05, 0.05])
    with pytest.raises(InputError, match="vertices"):
        scan_mesh(s, np.zeros((4, 2)), box.faces)
    with pytest.raises(InputError, match="face indices"):
        scan_mesh(s, box.vertices, box.faces + 100)
    with pytest.raises(InputError, match="pose"):
        scan_mesh(s, box.vertices, box.faces, pose=np.eye(3))


# ------------------------------------------------------------------ scenery, pose, empty frames

def test_extra_meshes_label_and_occlude():
    s = load_sensor("ouster-os1-128")
    man = Mannequin()
    body = man.vertices(0.4, np.pi, (10.0, 0.0, -1.8))
    wall = _quad(0, 0, 0, 0, 0)
    wall = (np.array([[14.0, -3, -1.8], [14.0, 3, -1.8], [14.0, 3, 1.0], [14.0, -3, 1.0]]),
            np.array([[0, 1, 2], [0, 2, 3]]))
    ground = _quad(-30, 30, -30, 30, -1.8)
    scan = scan_mesh(s, body, man.faces, extra_meshes=[wall, ground])
    alone = scan_mesh(s, body, man.faces)
    on_body = scan.label == 0
    assert set(np.unique(scan.label)) == {0, 1, 2}
    assert on_body.sum() == len(alone)
    assert np.allclose(scan.points[scan.label == 1, 0], 14.0, atol=1e-4)
    assert np.allclose(scan.points[scan.label == 2, 2], -1.8, atol=1e-4)
    # No wall point sits straight behind a body point: the body occludes it.
    key = lambda sc, m: set(zip(sc.ring[m], sc.column[m]))
    assert not key(scan, scan.label == 1) & key(scan, on_body)
    # Wall and ground points appear only inside the culled box around the body (+ margin).
    az = np.degrees(np.arctan2(scan.points[:, 1], scan.points[:, 0]))
    assert np.abs(az).max() < 10


def test_pose_moves_the_sensor():
    s = load_sensor("ouster-os1-128")
    man = Mannequin()
    v_s = man.vertices(0.7, 2.5, (11.0, -2.0, -5.2))
    yaw, tilt = 0.8, np.radians(-10.0)
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(tilt), 0, np.sin(tilt)], [0, 1, 0], [-np.sin(tilt), 0, np.cos(tilt)]])
    pose = np.eye(4)
    pose[:3, :3] = Rz @ Ry
    pose[:3, 3] = [3.0, -4.0, 5.5]
    v_w = v_s @ pose[:3, :3].T + pose[:3, 3]
    a = scan_mesh(s, v_s, man.faces)
    b = scan_mesh(s, v_w, man.faces, pose=pose)
    assert len(a) > 50 and len(a) == len(b)
    assert np.allclose(a.points, b.points, atol=1e-6)
    assert np.array_equal(a.column, b.column)


def test_out_of_range_body_gives_empty_scan():
    s = load_sensor("ouster-os0-128")                 # 50 m maximum range
    man = Mannequin()
    for pos in [(400.0, 0.0, 0.0), (60.0, 0.0, -1.0)]:
        scan = scan_mesh(s, man.vertices(0.0, 0.0, pos), man.faces)
        assert len(scan) == 0
        assert scan.points.shape == (0, 3) and scan.ring.shape == (0,) and scan.label.dtype == np.int32
    # A body above every beam also casts nothing.
    s = load_sensor("ouster-os2-128")
    assert len(scan_mesh(s, man.vertices(0.0, 0.0, (5.0, 0.0, 10.0)), man.faces)) == 0


def test_moving_extra_meshes_other_people():
    """An extra mesh given as keyframes moves like the body (rolling shutter too),
    and a cached scene follows its new vertices on the next call."""
    s = load_sensor("ouster-os1-64")
    man = Mannequin()
    body = man.vertices(0.0, np.pi, (14.0, 0.0, -1.7))
    T = s.frame_period
    wall = np.array([[10.0, -1.0, -1.7], [10.0, 1.0, -1.7], [10.0, 1.0, 0.5], [10.0, -1.0, 0.5]])
    wf = np.array([[0, 1, 2], [0, 2, 3]])
    speed = 4.0
    keys = np.stack([wall, wall + [speed * T, 0, 0]])
    body_keys = np.stack([body, body])
    scan = scan_mesh(s, body_keys, man.faces, times=[0.0, T], extra_meshes=[(keys, wf)],
                     motion_tolerance_m=1e-4)
    on_wall = scan.label == 1
    assert on_wall.sum() > 20
    assert np.allclose(scan.points[on_wall, 0], 10.0 + speed * scan.time[on_wall], atol=2e-4)
    # The wall (2 m wide at 10 m) hides the middle of the body behind it.
    assert not np.any((scan.label == 0) & (np.abs(scan.points[:, 1]) < 0.5) & (scan.points[:, 2] < 0.4))
    # Same topology, wall moved 1 m away: the cached scene must use the new vertices.
    moved = scan_mesh(s, body_keys, man.faces, times=[0.0, T], extra_meshes=[(keys + [1.0, 0, 0], wf)],
                      motion_tolerance_m=1e-4)
    w2 = moved.label == 1
    assert np.allclose(moved.points[w2, 0], 11.0 + speed * moved.time[w2], atol=2e-4)
    with pytest.raises(InputError, match="extra_meshes\\[0\\]"):
        scan_mesh(s, body_keys, man.faces, times=[0.0, T], extra_meshes=[(keys[:, :3], wf)])
