"""`scan_mesh`: one LiDAR frame of a (moving) body mesh and optional static scenery.

    scan = scan_mesh(sensor, vertices, faces, noise=None, seed=0, times=None,
                     extra_meshes=None, pose=None)

The Embree scene (and its BVH) is kept between calls while the body's faces
and the static meshes stay the same; a new pose only refits it. `Scanner`
holds that state explicitly for callers that prefer it.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections import OrderedDict
from typing import Any, Sequence

import numpy as np

from common.errors import InputError
from simulate import noise as nz
from simulate.compiled import helper
from simulate.memo import ByIdentity
from simulate.embree import INVALID_ID, Scene
from simulate.raycast import Keyframes, Rays, cast_rolling, culled_rays, frame_rays
from simulate.sensors import Sensor

_compiled = helper("perturb", "mix", "refine", "signal", "returns", "finish", "noise_pre", "noise_mid",
                   "noise_post")

# Rolling-shutter bins: no vertex moves more than this between a ray's firing
# time and the time its bin was cast at (a third of a typical 3 cm range sigma).
MOTION_TOLERANCE_M = 0.01


@dataclasses.dataclass
class Scan:
    """One frame's returns, in firing order."""

    points: np.ndarray      # (N,3) float64, sensor frame (x forward, y left, z up)
    ring: np.ndarray        # (N,) int32, range-image row, 0 = highest beam
    column: np.ndarray      # (N,) int32, firing column (ray index in the frame for Livox)
    time: np.ndarray        # (N,) float64, seconds from frame start
    # (N,) float64, range as the sensor reports it (m): from the beam origin, plus the
    # Ouster beam-to-axis offset; noisy and quantised when noise is on.
    range: np.ndarray
    intensity: np.ndarray   # (N,) float64 in [0, 1]
    label: np.ndarray       # (N,) int32, 0 = body, i = extra_meshes[i - 1]
    # (N,) int16, SMPL part 0..23 of the hit triangle (motions.parts.triangle_parts) on a
    # mesh whose parts were given (the body, other people); -1 elsewhere.
    part: np.ndarray
    # (N,) bool, the beam's footprint straddled an edge (noise.mix_footprint: a sub-ray
    # missed, or hit another surface than the one reported). A thin ray (no divergence,
    # or noise off) has no footprint to straddle: always False.
    boundary: np.ndarray

    def __len__(self) -> int:
        return len(self.range)

    @classmethod
    def empty(cls) -> "Scan":
        i, f = np.zeros(0, np.int32), np.zeros(0)
        return cls(np.zeros((0, 3)), i, i.copy(), f, f.copy(), f.copy(), i.copy(),
                   np.zeros(0, np.int16), np.zeros(0, bool))


def _as_mesh(item: Any, where: str) -> tuple[np.ndarray, np.ndarray, Any]:
    """(vertices, faces[, reflectivity]) tuple or any object with .vertices/.faces (trimesh).
    Vertices (V,3) are static; keyframes (K,V,3) move with the body's `times`. The
    reflectivity is one value or one per triangle (F,)."""
    refl = None
    if hasattr(item, "vertices") and hasattr(item, "faces"):
        v, f = item.vertices, item.faces
    elif isinstance(item, (tuple, list)) and len(item) in (2, 3):
        v, f = item[0], item[1]
        refl = None if len(item) == 2 else item[2]
    else:
        raise InputError(f"{where}: expected (vertices, faces), (vertices, faces, reflectivity) "
                         f"or a mesh object with .vertices and .faces")
    v = _check_vertices(v, where, keyframes=True)
    f = _check_faces(f, v.shape[-2], where)
    return v, f, _check_reflectivity(refl, len(f), f"{where} reflectivity")


def _check_reflectivity(refl: Any, num_faces: int, where: str) -> Any:
    """None, a float, or a read-only (F,) float64 array, each in [0, 1]."""
    if refl is None:
        return None
    r = np.asarray(refl, dtype=np.float64)
    if r.ndim == 0:
        r = float(r)
        if not 0.0 <= r <= 1.0:
            raise InputError(f"{where}: expected a reflectivity in [0, 1], got {r}")
        return r
    if r.shape != (num_faces,) or not np.all((r >= 0.0) & (r <= 1.0)):
        raise InputError(f"{where}: expected one reflectivity in [0, 1] per triangle ({num_faces},), "
                         f"got shape {r.shape}")
    return r


def _same_reflectivity(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)
    return a == b


def _check_vertices(v: Any, where: str, keyframes: bool = False, finite: bool = True) -> np.ndarray:
    # float32 stays float32: it is what Embree reads, and skinned bodies come as float32,
    # so per-frame interpolation runs without float64 copies.
    v = np.asarray(v)
    if v.dtype != np.float32:
        v = v.astype(np.float64, copy=False)
    ok = v.ndim == 2 and v.shape[1] == 3 or (keyframes and v.ndim == 3 and v.shape[2] == 3)
    if not ok or v.shape[-2] == 0:
        want = "(V,3) or keyframes (K,V,3)" if keyframes else "(V,3)"
        raise InputError(f"{where}: expected vertices of shape {want}, got {v.shape}")
    if finite and not np.all(np.isfinite(v)):
        raise InputError(f"{where}: vertices contain NaN or inf")
    return v


def _check_faces(f: Any, nv: int, where: str) -> np.ndarray:
    f = np.asarray(f)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"{where}: expected integer faces of shape (F,3), got {f.dtype} {f.shape}")
    if f.min() < 0 or f.max() >= nv:
        raise InputError(f"{where}: face indices must lie in 0..{nv - 1}")
    return f


def _check_parts(parts: Any, num_faces: int, where: str) -> np.ndarray:
    if parts is None:
        return np.full(num_faces, -1, np.int16)
    p = np.asarray(parts)
    if p.shape != (num_faces,) or not np.issubdtype(p.dtype, np.integer) or p.min() < -1 or p.max() > 32767:
        raise InputError(f"{where}: expected ({num_faces},) integer body parts (-1 for none), "
                         f"got {p.dtype} {p.shape}")
    return p.astype(np.int16)


def _check_pose(pose: Any) -> np.ndarray:
    if pose is None:
        return np.eye(4)
    m = np.asarray(pose, dtype=np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)) or not np.allclose(m[3], [0, 0, 0, 1]) \
            or not np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-6):
        raise InputError("pose: expected a rigid 4x4 world_from_sensor matrix")
    return m


# The 8 corners of a box as a mask: True takes the max, False the min coordinate.
_CORNERS = np.array([[i & 1, i & 2, i & 4] for i in range(8)], dtype=bool)


class Scanner:
    """An Embree scene with a deformable body and other meshes, for any sensor.

    `extra_meshes` with (V,3) vertices are static. Those given as keyframes
    (K,V,3) are deformable too (other people): their topology is fixed here and
    their vertices come with each `scan` call (`extra_vertices`).
    `parts` (F,) is the SMPL part of each body triangle (motions.parts.triangle_parts),
    `extra_parts` one (F_i,) array or None per extra mesh; returns on a mesh without
    parts get part -1.
    """

    def __init__(self, faces: np.ndarray, num_vertices: int,
                 extra_meshes: Sequence[Any] | None = None, *, parts: np.ndarray | None = None,
                 extra_parts: Sequence[np.ndarray | None] | None = None):
        self.faces = _check_faces(faces, num_vertices, "faces").astype(np.int64)
        self.num_vertices = num_vertices
        # A culled frame casts a few hundred rays per refit: cheap refits beat fast traversal.
        self.scene = Scene(compact=True)
        self.body_id = self.scene.add_mesh(np.zeros((num_vertices, 3)), self.faces, dynamic=True)
        self.extras = [_as_mesh(m, f"extra_meshes[{i}]") for i, m in enumerate(extra_meshes or ())]
        self.dynamic = [i for i, (v, _, _) in enumerate(self.extras) if v.ndim == 3]
        for v, f, _ in self.extras:
            if v.ndim == 3:
                self.scene.add_mesh(np.zeros(v.shape[1:]), f, dynamic=True)
            else:
                self.scene.add_mesh(v, f)
        # Triangle corners of the static meshes, for exact float64 hit distances.
        self._extra_tris = [v[f] if v.ndim == 2 else None for v, f, _ in self.extras]
        self._faces = [self.faces] + [f for _, f, _ in self.extras]     # by geometry id
        # What the compiled refinement reads: int64 faces, float64 static triangles (by id).
        self._faces64 = [np.ascontiguousarray(f, np.int64) for f in self._faces]
        self._static_geoms = [None] + [None if t is None else (np.ascontiguousarray(t, np.float64),)
                                       for t in self._extra_tris]
        # Triangle t of geometry g is row base[g] + t of the per-triangle tables.
        counts = [len(f) for f in self._faces]
        self._tri_base = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        extra_parts = list(extra_parts) if extra_parts is not None else [None] * len(self.extras)
        if len(extra_parts) != len(self.extras):
            raise InputError(f"extra_parts: expected one entry per extra mesh ({len(self.extras)}), "
                             f"got {len(extra_parts)}")
        self._parts = np.concatenate([_check_parts(p, n, where) for p, n, where in zip(
            [parts] + extra_parts, counts, ["parts"] + [f"extra_parts[{i}]" for i in range(len(self.extras))])])
        self._refl: tuple | None = None

    def matches(self, faces: np.ndarray, num_vertices: int, extra_meshes: Sequence[Any] | None) -> bool:
        extra_meshes = list(extra_meshes or ())
        if num_vertices != self.num_vertices or faces.shape != self.faces.shape \
                or not np.array_equal(faces, self.faces) or len(extra_meshes) != len(self.extras):
            return False
        for i, (item, (v, f, refl)) in enumerate(zip(extra_meshes, self.extras)):
            ev, ef, er = _as_mesh(item, f"extra_meshes[{i}]")
            if not _same_reflectivity(er, refl) or ev.ndim != v.ndim or ev.shape[-2] != v.shape[-2] or ef.shape != f.shape \
                    or not np.array_equal(ef, f) or (v.ndim == 2 and not np.array_equal(ev, v)):
                return False
        return True

    def scan(self, sensor: Sensor, vertices: np.ndarray, noise: Any = None, seed: int | np.random.Generator = 0,
             times: np.ndarray | None = None, pose: np.ndarray | None = None, *,
             frame_index: int = 0, cull: bool = True, reflectivity: float | np.ndarray | None = None,
             motion_tolerance_m: float = MOTION_TOLERANCE_M,
             extra_vertices: Sequence[np.ndarray] | None = None) -> Scan:
        """One sweep; the noise draws from `default_rng(seed)` (`seed` may be that generator,
        simulate.rng.FrameGenerators). `extra_vertices` holds the current (V,3) or (K,V,3)
        vertices of each deformable extra mesh, in order (K as for the body). `reflectivity` is the
        body's, one value or one per triangle (F,) (clothing; simulate.reflectivity)."""
        keyframes, key_times = _keyframes(vertices, times, self.num_vertices)
        body = Keyframes(keyframes, key_times)
        movers = [(self.body_id, body)] + self._movers(extra_vertices, key_times)
        cfg = nz.resolve_noise(sensor, noise)
        consts = _sensor_constants(sensor)
        R, t = consts.lidar_in_world(pose)
        fp = _footprint(cfg)

        lo_w, hi_w = body.box()
        # The box is not finite where a vertex is not, so this checks every vertex.
        if not all(map(math.isfinite, lo_w.tolist() + hi_w.tolist())):
            raise InputError("vertices: contain NaN or inf")
        if cull:
            corners = np.where(_CORNERS, hi_w, lo_w)
            c_l = (corners - t) @ R                    # lidar frame: R^T (p - t)
            rays = culled_rays(sensor, c_l.min(axis=0), c_l.max(axis=0), frame_index, extra_margin=fp.margin)
        else:
            rays = frame_rays(sensor, frame_index)
        if len(rays) == 0:
            return Scan.empty()

        dist, power, label, offset, tri, edge = self._cast(sensor, consts, rays, R, t, movers, cfg, fp,
                                                           reflectivity, motion_tolerance_m)
        # The returns, then (after noise) those reported: indices into `rays`, which are
        # gathered once at the end.
        got, dist, power, reported, bias = _returns(dist, power, offset, rays.beam,
                                                    fp.bias(sensor) if cfg is not None else None)
        u = p_detect = None
        if cfg is not None:
            noise_of = _noise_compiled if fp.compiled_noise(sensor) else _noise
            reported, inten, u, p_detect = noise_of(cfg, fp, sensor, np.random.default_rng(seed), dist, power,
                                                    reported, bias)
        else:
            inten = nz.intensity(sensor.intensity, power, dist)
        return self._kept(sensor, consts, rays, got, reported, inten, u, p_detect, offset, label, tri, edge)

    def _kept(self, sensor: Sensor, consts: "_SensorConstants", rays: Rays, got: np.ndarray,
              reported: np.ndarray, inten: np.ndarray, u: np.ndarray | None, p_detect: np.ndarray | None,
              offset: np.ndarray, label: np.ndarray, tri: np.ndarray, edge: np.ndarray | None) -> Scan:
        """The returns reported (drawn below their detection probability, if noise, and inside
        the range limits) as a Scan; per return: got (their rays), reported, inten, u, p_detect;
        per ray: offset, label, tri, edge."""
        if _compiled is not None and _finish_ready(rays, tri, label):
            n = len(got)
            pts, rep, inten_o, time = np.empty((n, 3)), np.empty(n), np.empty(n), np.empty(n)
            ring, col, lab = np.empty(n, np.int32), np.empty(n, np.int32), np.empty(n, np.int32)
            part, edges = np.empty(n, np.int16), np.empty(n, bool)
            none = np.zeros(0)
            k = _compiled.finish(got, reported, inten, none if u is None else u, none if u is None else p_detect,
                                 sensor.min_range_m, sensor.max_range_m, offset, label, tri,
                                 np.zeros(0, bool) if edge is None else edge, rays.origins, rays.dirs, rays.beam,
                                 rays.column, rays.time, _NO_RING if consts.ring is None else consts.ring,
                                 self._parts, pts, ring, col, time, rep, inten_o, lab, part, edges)
            return Scan(pts[:k] @ consts.rotation_t + consts.translation, ring[:k], col[:k], time[:k], rep[:k],
                        inten_o[:k], lab[:k], part[:k], edges[:k])
        keep = (reported >= sensor.min_range_m) & (reported <= sensor.max_range_m)
        if u is not None:
            keep &= u < p_detect
        ray = got[keep]
        reported, inten = reported[keep], inten[keep]
        edge = edge[ray] if edge is not None else np.zeros(len(ray), bool)
        # The point sits along the beam at the reported range (noise moves it along the beam).
        p_l = rays.origins[ray] + (reported - offset[ray])[:, None] * rays.dirs[ray]
        ring = consts.ring[rays.beam[ray]] if consts.ring is not None else np.zeros(len(ray), np.int32)
        return Scan(p_l @ consts.rotation_t + consts.translation, ring, rays.column[ray].astype(np.int32),
                    rays.time[ray].astype(np.float64, copy=False), reported, inten, label[ray].astype(np.int32),
                    self._parts[tri[ray]], edge)

    def _movers(self, extra_vertices: Sequence[np.ndarray] | None,
                key_times: np.ndarray) -> list[tuple[int, Keyframes]]:
        if not self.dynamic:
            return []
        if extra_vertices is None or len(extra_vertices) != len(self.dynamic):
            raise InputError(f"extra_vertices: expected the vertices of {len(self.dynamic)} deformable "
                             f"extra mesh(es), got {0 if extra_vertices is None else len(extra_vertices)}")
        out = []
        for i, v in zip(self.dynamic, extra_vertices):
            v = _check_vertices(v, f"extra_meshes[{i}]", keyframes=True)
            nv = self.extras[i][0].shape[1]
            v = _contiguous(v)
            if v.shape[1] != nv or len(v) not in (1, len(key_times)):
                raise InputError(f"extra_meshes[{i}]: expected ({nv},3) or ({len(key_times)},{nv},3) "
                                 f"vertices, got {v.shape}")
            out.append((i + 1, Keyframes(v, key_times[:len(v)])))
        return out

    def _cast(self, sensor: Sensor, consts: "_SensorConstants", rays: Rays, R: np.ndarray, t: np.ndarray,
              movers: list[tuple[int, Keyframes]], cfg: nz.NoiseConfig | None, fp: "_Footprint",
              reflectivity: Any, tolerance: float):
        """One return per ray: distance from the beam origin (inf = none), return
        power, label, the beam's range offset, the row of the hit triangle in the
        per-triangle tables (any row for a miss) and the footprint edge flag (None
        for a thin ray)."""
        s = len(fp.offsets)
        if s > 1:
            sub_dirs = fp.perturb(rays.dirs)
            sub_orig, sub_time = np.repeat(rays.origins, s, axis=0), np.repeat(rays.time, s)
        else:
            sub_dirs, sub_orig, sub_time = rays.dirs, rays.origins, rays.time
        o_w = sub_orig @ R.T + t
        d_w = sub_dirs @ R.T
        offset = consts.range_offset[rays.beam] if consts.range_offset is not None else np.zeros(len(rays))
        # Range limits apply to the reported range; cast a little wider and filter after noise.
        tnear = max(0.0, sensor.min_range_m - float(offset.max()) - 1e-3)
        tfar = sensor.max_range_m + 1e-3
        hits, bins, mids = cast_rolling(self.scene, movers, o_w, d_w, sub_time, tnear, tfar, tolerance)
        dist, cos_inc = self._refine(o_w, d_w, hits, bins, movers, mids)
        # geomID as int32 reads INVALID_ID as -1, the label of a miss.
        label = hits.geom.view(np.int32).astype(np.int64)
        # A miss (label -1) picks the last geometry's base: its row is never used.
        tri = self._tri_base[label] + hits.prim
        # A miss picks the last label's or any triangle's reflectivity: its power is 0
        # whatever the reflectivity.
        per_label, per_tri = self._reflectivities(sensor, reflectivity)
        if _compiled is not None:
            power = np.empty(len(dist))
            _compiled.signal(per_label if per_tri is None else per_tri, label if per_tri is None else tri,
                             cos_inc, dist, power)
        else:
            power = nz.return_signal(per_label[label] if per_tri is None else per_tri[tri], cos_inc, dist)
        if s == 1:
            return dist, power, label, offset, tri, None
        n = len(rays)
        if _compiled is not None:
            out_d, out_p = np.empty(n), np.empty(n)
            out_l, out_t, edge = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, bool)
            _compiled.mix(dist, power, label, tri, fp.weights, cfg.mix_distance_m, out_d, out_p, out_l, out_t, edge)
            return out_d, out_p, out_l, offset, out_t, edge
        # Most culled beams miss the body with every sub-ray: only the others are mixed.
        seen = np.zeros(n, bool)
        seen[(label >= 0).nonzero()[0] // s] = True
        beams = seen.nonzero()[0]
        rows = (beams[:, None] * s + np.arange(s)).ravel()
        d_b, p_b, l_b, pick, e_b = nz.mix_footprint(dist[rows].reshape(-1, s), power[rows].reshape(-1, s),
                                                    label[rows].reshape(-1, s), fp.weights, cfg.mix_distance_m)
        out_d, out_p = np.full(n, np.inf), np.zeros(n)
        out_l, out_t = np.full(n, -1, np.int64), np.zeros(n, np.int64)
        edge = np.zeros(n, bool)
        out_d[beams], out_p[beams], out_l[beams], edge[beams] = d_b, p_b, l_b, e_b
        out_t[beams] = tri[beams * s + pick]
        return out_d, out_p, out_l, offset, out_t, edge

    def _reflectivities(self, sensor: Sensor, body: Any) -> tuple[np.ndarray, np.ndarray | None]:
        """Reflectivity per label (body, then each extra mesh) and, where any mesh has one
        per triangle, per row of the triangle tables (else None); kept for the last
        sensor and body reflectivity (an array by identity: callers pass the same one)."""
        cached = self._refl
        if cached is None or cached[0] is not sensor or not (
                cached[1] is body or (not isinstance(body, np.ndarray) and _same_reflectivity(cached[1], body))):
            body = _check_reflectivity(body, len(self.faces), "reflectivity")
            values = [sensor.intensity.body_reflectivity if body is None else body] + [
                sensor.intensity.background_reflectivity if r is None else r for _, _, r in self.extras]
            arrays = [isinstance(r, np.ndarray) for r in values]
            per_label = np.array([np.nan if a else r for r, a in zip(values, arrays)])
            per_tri = None
            if any(arrays):
                per_tri = np.concatenate([r if a else np.full(len(f), r)
                                          for r, a, f in zip(values, arrays, self._faces)])
            self._refl = cached = (sensor, body, per_label, per_tri)
        return cached[2], cached[3]

    def _refine(self, o: np.ndarray, d: np.ndarray, hits, bins: np.ndarray,
                movers: list[tuple[int, Keyframes]], mids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Float64 hit distances (hits.dist refined in place) and cos(incidence) from the
        hit triangles' planes (Embree works in float32)."""
        dist = hits.dist.astype(np.float64, copy=False)
        cos = np.zeros(len(dist))
        if _compiled is not None and len(mids) == 1 and all(k.vertices.dtype == np.float32 for _, k in movers):
            geoms = list(self._static_geoms)
            for gid, keys in movers:
                j, w = keys.segment(mids[0])
                geoms[gid] = (keys.vertices[j], keys.vertices[j + 1] if w != 0.0 else keys.vertices[j], w,
                              self._faces64[gid])
            _compiled.refine(dist, cos, hits.geom, hits.prim, o, d, geoms)
            return dist, cos
        hit = (hits.geom != INVALID_ID).nonzero()[0]
        if len(hit) == 0:
            return dist, cos
        p = hits.prim[hit]
        if not self.extras and len(mids) == 1:      # the usual case: the body alone, cast at one time
            keys = movers[0][1]
            tri = keys.at(*keys.segment(mids[0]), index=self.faces[p]).astype(np.float64)
        else:
            tri = np.empty((len(hit), 3, 3))
            g = hits.geom[hit]
            for gid, keys in movers:
                on = (g == gid).nonzero()[0]
                if len(on) == 0:
                    continue
                f = self._faces[gid]
                if len(mids) == 1:
                    tri[on] = keys.at(*keys.segment(mids[0]), index=f[p[on]])
                    continue
                bb = bins[hit[on]]
                for b in np.unique(bb):
                    sel = on[bb == b]
                    tri[sel] = keys.at(*keys.segment(mids[b]), index=f[p[sel]])
            for k, tris in enumerate(self._extra_tris):
                if tris is not None:
                    sel = (g == k + 1).nonzero()[0]
                    tri[sel] = tris[p[sel]]
        e1, e2 = (tri[:, 1] - tri[:, 0]).T, (tri[:, 2] - tri[:, 0]).T
        n = np.array([e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                      e1[0] * e2[1] - e1[1] * e2[0]])
        n /= np.maximum(np.sqrt((n * n).sum(axis=0)), 1e-300)
        dn = (d[hit].T * n).sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t64 = ((tri[:, 0] - o[hit]).T * n).sum(axis=0) / dn
        t32 = dist[hit]
        good = np.isfinite(t64) & (np.abs(t64 - t32) <= 1e-3 * np.maximum(1.0, t32))
        dist[hit] = np.where(good, t64, t32)
        cos[hit] = np.abs(dn)
        return dist, cos


def _keyframes(vertices: Any, times: Any, nv: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    v = _contiguous(_check_vertices(vertices, "vertices", keyframes=True, finite=False))
    if nv is not None and v.shape[1] != nv:
        raise InputError(f"vertices: expected {nv} vertices per frame, got {v.shape[1]}")
    if len(v) == 1:
        return v, np.zeros(1) if times is None else _check_times(times, 1)
    if times is None:
        raise InputError(f"times: {len(v)} keyframes of vertices need their times (K,) in seconds")
    return v, _check_times(times, len(v))


def _contiguous(v: np.ndarray) -> np.ndarray:
    """Keyframes (K,V,3) in one C-contiguous block. A frame's keyframes sliced from a
    vertex-major skinning batch are strided, and every later pass over them (box,
    deltas, refit) would pay for it; copying whole xyz triples as 12-byte items is
    ~3x faster than numpy's copy with an inner loop of 3."""
    v = v[None] if v.ndim == 2 else v
    if v.flags.c_contiguous:
        return v
    if v.strides[-1] != v.itemsize:
        return np.ascontiguousarray(v)
    triples = v.view(np.dtype((np.void, 3 * v.itemsize)))[..., 0]
    return np.ascontiguousarray(triples).view(v.dtype).reshape(v.shape)


def _check_times(times: Any, k: int) -> np.ndarray:
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    tl = t.tolist()         # a handful of keyframes: Python checks them faster than numpy
    if t.shape != (k,) or not all(map(math.isfinite, tl)) or not all(a < b for a, b in zip(tl, tl[1:])):
        raise InputError(f"times: expected {k} increasing finite times in seconds, got {np.asarray(times)!r}")
    return t


_BIAS_CACHE: dict[tuple, np.ndarray] = {}


def _laser_bias(sensor: Sensor, cfg: nz.NoiseConfig) -> np.ndarray:
    key = (sensor.num_beams, cfg.laser_bias_sigma_m, cfg.bias_seed)
    if key not in _BIAS_CACHE:
        _BIAS_CACHE[key] = nz.laser_bias(cfg, sensor.num_beams)
    return _BIAS_CACHE[key]


# Per-frame work on ~100 rays costs ~1 us per numpy call, so what depends only on the
# sensor or the noise settings is derived once per object.
_MAX_CACHED = 8


_NO_RING = np.zeros(0, np.int32)


def _returns(dist: np.ndarray, power: np.ndarray, offset: np.ndarray, beam: np.ndarray,
             bias: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """The rays with a return (finite dist): their indices, dist, power, dist + offset and
    the beam's bias (bias[beam]; None without a bias table)."""
    if _compiled is not None and beam.dtype == np.int64 and all(
            a.dtype == np.float64 and a.flags.c_contiguous for a in (dist, power, offset)) \
            and (bias is None or bias.dtype == np.float64):
        n = len(dist)
        got, d, p, rep, b = np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        m = _compiled.returns(dist, power, offset, np.ascontiguousarray(beam), np.zeros(0) if bias is None else bias,
                              got, d, p, rep, b)
        return got[:m], d[:m], p[:m], rep[:m], None if bias is None else b[:m]
    got = np.isfinite(dist).nonzero()[0]
    dist = dist[got]
    return got, dist, power[got], dist + offset[got], None if bias is None else bias[beam[got]]


def _noise(cfg: nz.NoiseConfig, fp: "_Footprint", sensor: Sensor, gen: np.random.Generator, dist: np.ndarray,
           power: np.ndarray, reported: np.ndarray, bias: np.ndarray) -> tuple[np.ndarray, ...]:
    """The returns' noisy reported range, intensity, detection draw u and detection
    probability (a return is reported where u < p), from `gen`."""
    # Fixed draw order (drop, range, intensity) over the returns, so a seed fixes the frame.
    u = gen.random(len(dist))
    gain = fp.gain(sensor)
    snr = nz.snr(cfg, power, gain) if cfg.rated_snr > 0 else None
    reported = nz.noisy_range(cfg, reported, bias, gen, sensor.range_resolution_m,
                              nz.range_sigma(cfg, snr, fp.sigma_table))
    inten = nz.intensity(sensor.intensity, power, dist)
    if snr is not None:
        # The intensity is the same signal: its relative noise is 1/SNR.
        inten = np.clip(inten * (1.0 + gen.standard_normal(len(inten)) / snr), 0.0, 1.0)
    if cfg.intensity_sigma > 0:
        inten = np.clip(inten + gen.normal(0.0, cfg.intensity_sigma, len(inten)), 0.0, 1.0)
    return reported, inten, u, nz.detection_probability(cfg, power, gain)


def _noise_compiled(cfg: nz.NoiseConfig, fp: "_Footprint", sensor: Sensor, gen: np.random.Generator,
                    dist: np.ndarray, power: np.ndarray, reported: np.ndarray,
                    bias: np.ndarray) -> tuple[np.ndarray, ...]:
    """`_noise` with its arithmetic in three compiled calls around numpy's log, interp, exp
    and draws (the same values, the same draws in the same order): ~40 numpy calls on a
    frame's ~100 returns took 150-200 us of it."""
    m = len(dist)
    none = np.zeros(0)
    u = gen.random(m)
    gain = fp.gain(sensor)
    threshold = cfg.detect_reflectivity / cfg.detect_range_m ** 2
    with_snr = cfg.rated_snr > 0
    table = fp.sigma_table if with_snr and cfg.range_sigma_snr else None
    pre = np.empty((4, m))      # snr, range_sigma's and detection's log arguments, intensity's exp argument
    _compiled.noise_pre(power, dist, gain * cfg.rated_snr / threshold if with_snr else 0.0, gain,
                        -sensor.intensity.attenuation_per_m, pre)
    log_snr = np.log(pre[1]) if table is not None else none
    interp = np.interp(log_snr, table[0], table[1]) if table is not None else none
    log_det = np.log(pre[2])
    attenuation = np.exp(pre[3])
    mid = np.empty((2, m))      # log sigma, detection's exp argument
    _compiled.noise_mid(log_snr, interp, log_det, table[0][0] if table is not None else 0.0,
                        table[1][0] if table is not None else 0.0, table[2] if table is not None else 0.0,
                        np.log(threshold), cfg.detect_softness, mid)
    sigma_exp = np.exp(mid[0]) if table is not None else none
    noisy = (cfg.max_range_sigma_m > 0 and bool((sigma_exp > 0).any())) if table is not None else cfg.range_sigma_m > 0
    z_range = gen.standard_normal(m) if noisy else none
    z_snr = gen.standard_normal(m) if with_snr else none
    z_intensity = gen.normal(0.0, cfg.intensity_sigma, m) if cfg.intensity_sigma > 0 else none
    out = np.empty((3, m))      # reported, intensity, detection probability
    resolution = sensor.range_resolution_m if cfg.quantize and sensor.range_resolution_m > 0 else 0.0
    _compiled.noise_post(reported, bias, sigma_exp, cfg.range_sigma_m, cfg.max_range_sigma_m, z_range, resolution,
                         power, dist, attenuation, pre[0] if with_snr else none, z_snr, z_intensity,
                         1.0 - cfg.drop_rate, np.exp(mid[1]), out)
    return out[0], out[1], u, out[2]


def _noise_paths_agree(cfg: nz.NoiseConfig, fp: "_Footprint", sensor: Sensor) -> bool:
    """Whether `_noise_compiled` gives `_noise`'s bits for this setting and sensor, on returns
    from 0.3 to 300 m and signals down to none (numpy's SIMD min, max and clip follow the
    CPU; the compiled twin follows numpy's documented NaN and zero rules)."""
    gen = np.random.default_rng(0)
    m = 517
    dist = np.concatenate([gen.uniform(0.3, 300.0, m - 5), [0.3, 1.0, 12.0, 28.0, 300.0]])
    power = gen.uniform(0.0, 1.0, m) * np.abs(gen.normal(0.0, 1.0, m)) / dist ** 2
    power[::37] = 0.0
    bias_table = fp.bias(sensor)
    bias = bias_table[gen.integers(0, len(bias_table), m)]
    reported = dist + gen.uniform(0.0, 0.03, m)
    with np.errstate(all="ignore"):     # no signal: SNR 0, its 1/SNR noise inf
        a = _noise(cfg, fp, sensor, np.random.default_rng(1), dist, power, reported, bias)
    b = _noise_compiled(cfg, fp, sensor, np.random.default_rng(1), dist, power, reported, bias)
    return all(x.dtype == y.dtype and x.tobytes() == y.tobytes() for x, y in zip(a, b))


def _finish_ready(rays: Rays, tri: np.ndarray, label: np.ndarray) -> bool:
    """Whether the compiled finish takes these arrays (its dtypes, C order)."""
    return (rays.beam.dtype == rays.column.dtype == tri.dtype == label.dtype == np.int64
            and rays.time.dtype == rays.origins.dtype == rays.dirs.dtype == np.float64
            and all(a.flags.c_contiguous for a in (rays.beam, rays.column, rays.time, rays.origins, rays.dirs,
                                                    tri, label)))


class _SensorConstants:
    """Arrays derived from a sensor's fixed fields."""

    def __init__(self, sensor: Sensor):
        L = sensor.lidar_to_sensor_matrix
        self.matrix = L
        self.rotation_t, self.translation = L[:3, :3].T, L[:3, 3]
        spinning = sensor.kind == "spinning"
        self.ring = sensor.beam_arrays["ring"].astype(np.int32) if spinning else None
        self.range_offset = sensor.beam_arrays["range_offset"] if spinning else None
        # The lidar in the world without a pose, computed as with one (identity @ L).
        self._unposed = self._split(np.eye(4) @ L)

    @staticmethod
    def _split(world_from_lidar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return world_from_lidar[:3, :3], world_from_lidar[:3, 3]

    def lidar_in_world(self, pose: Any) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of world_from_lidar for a world_from_sensor `pose` (None = identity)."""
        if pose is None:
            return self._unposed
        return self._split(_check_pose(pose) @ self.matrix)


_SENSORS: ByIdentity[_SensorConstants] = ByIdentity(_MAX_CACHED)


def _sensor_constants(sensor: Sensor) -> _SensorConstants:
    return _SENSORS.get(sensor, _SensorConstants)


class _Footprint:
    """Sub-ray offsets and weights of a noise setting, the culling margin they need,
    its range-sigma table (noise.sigma_table) and the per-laser bias."""

    def __init__(self, cfg: nz.NoiseConfig | None):
        self.cfg = cfg
        if cfg is None:
            self.offsets, self.weights, spread = np.zeros((1, 2)), np.ones(1), 0.0
        else:
            self.offsets, self.weights = nz.footprint_offsets(cfg)
            spread = float(np.abs(self.offsets).max())
            self.sigma_table = nz.sigma_table(cfg)
        # What perturb_directions derives from the offsets, for the compiled helper.
        self._tu, self._tv = np.tan(self.offsets[:, 0]), np.tan(self.offsets[:, 1])
        self._scale = 1.0 / np.sqrt(1.0 + self._tu * self._tu + self._tv * self._tv)
        self.margin = np.sqrt(2.0) * spread
        self._bias: tuple | None = None
        self._gain: tuple | None = None
        self._compiled_noise: tuple | None = None

    def perturb(self, dirs: np.ndarray) -> np.ndarray:
        """`noise.perturb_directions(dirs, offsets)`, in one compiled call where built."""
        if _compiled is not None:
            out = np.empty((len(dirs) * len(self.offsets), 3))
            if _compiled.perturb(np.ascontiguousarray(dirs, np.float64), self._tu, self._tv, self._scale, out):
                return out
        return nz.perturb_directions(dirs, self.offsets)

    def gain(self, sensor: Sensor) -> float:
        if self._gain is None or self._gain[0] is not sensor:
            dwell = sensor.column_period if self.cfg.rated_column_period_s is not None else 0.0
            self._gain = (sensor, nz.dwell_gain(self.cfg, dwell))
        return self._gain[1]

    def bias(self, sensor: Sensor) -> np.ndarray:
        if self._bias is None or self._bias[0] is not sensor:
            self._bias = (sensor, _laser_bias(sensor, self.cfg))
        return self._bias[1]

    def compiled_noise(self, sensor: Sensor) -> bool:
        """Whether the compiled noise model runs for this setting and sensor (it gives the
        numpy path's bits, checked once per pair)."""
        if _compiled is None:
            return False
        if self._compiled_noise is None or self._compiled_noise[0] is not sensor:
            self._compiled_noise = (sensor, _noise_paths_agree(self.cfg, self, sensor))
        return self._compiled_noise[1]


_FOOTPRINTS: ByIdentity[_Footprint] = ByIdentity(_MAX_CACHED)
_NO_NOISE = _Footprint(None)


def _footprint(cfg: nz.NoiseConfig | None) -> _Footprint:
    return _NO_NOISE if cfg is None else _FOOTPRINTS.get(cfg, _Footprint)


_WARNED_Y_UP = False


def _warn_if_y_up(v: np.ndarray) -> None:
    """Warn once when the mesh's height runs along y: a person's 1.0-2.3 m extent
    along y and at most a third of that along z (a body in SMPL's y-up frame)."""
    global _WARNED_Y_UP
    if _WARNED_Y_UP:
        return
    first = v.reshape(-1, v.shape[-2], 3)[0]
    with np.errstate(invalid="ignore"):
        ext_y, ext_z = float(np.ptp(first[:, 1])), float(np.ptp(first[:, 2]))
    if 1.0 <= ext_y <= 2.3 and ext_z < ext_y / 3:
        _WARNED_Y_UP = True
        warnings.warn(f"scan_mesh: the vertices span {ext_y:.2f} m along y and {ext_z:.2f} m along z, "
                      "like an upright person in SMPL's y-up frame; scan_mesh expects the sensor frame "
                      "(x forward, y left, z up): rotate the body first (y -> z)", UserWarning, stacklevel=3)


_SCANNERS: "OrderedDict[int, Scanner]" = OrderedDict()
_MAX_SCANNERS = 4


def _scanner_for(faces: Any, num_vertices: int, extra_meshes: Sequence[Any] | None,
                 parts: np.ndarray | None) -> Scanner:
    faces = _check_faces(faces, num_vertices, "faces")
    body_parts = _check_parts(parts, len(faces), "parts")
    for key, sc in _SCANNERS.items():
        if sc.matches(faces, num_vertices, extra_meshes) \
                and np.array_equal(sc._parts[:len(faces)], body_parts):
            _SCANNERS.move_to_end(key)
            return sc
    sc = Scanner(faces, num_vertices, extra_meshes, parts=parts)
    _SCANNERS[id(sc)] = sc
    while len(_SCANNERS) > _MAX_SCANNERS:
        _SCANNERS.popitem(last=False)
    return sc


def scan_mesh(sensor: Sensor, vertices: np.ndarray, faces: np.ndarray, noise: Any = None, seed: int = 0,
              times: np.ndarray | None = None, extra_meshes: Sequence[Any] | None = None,
              pose: np.ndarray | None = None, *, frame_index: int = 0, cull: bool = True,
              reflectivity: float | np.ndarray | None = None, motion_tolerance_m: float = MOTION_TOLERANCE_M,
              parts: np.ndarray | None = None) -> Scan:
    """Scan a body mesh plus static scenery with one sweep of `sensor`.

    vertices: (V,3) static, or keyframes (K,V,3) at `times` (K,) seconds from
    frame start; each ray sees the body interpolated at its firing time. They are in
    the sensor frame, x forward, y left and z up (the world frame, z up, with `pose`):
    an SMPL body straight from body.forward is y-up and must be turned first (a
    UserWarning says so, once, when the vertices look like an upright y-up person).
    extra_meshes: (vertices, faces[, reflectivity]) tuples or trimesh meshes,
    static with (V,3) vertices or moving like the body with (K,V,3) keyframes
    (other people); their points get label i + 1. Coordinates are in the sensor frame
    unless `pose` (4x4 world_from_sensor) is given, then in the world frame.
    noise: None (exact), True / "default" (the sensor's defaults), a dict of
    overrides or a NoiseConfig; `seed` fixes every draw.
    frame_index: position in a Livox pattern; cull=False casts the whole frame;
    reflectivity: of the body, one value or one per triangle (default from the sensor's
    intensity section);
    motion_tolerance_m: rolling-shutter bin size;
    parts: (F,) SMPL part per body triangle (motions.parts.triangle_parts) for
    `Scan.part`; without it every part is -1.
    """
    v = _check_vertices(vertices, "vertices", keyframes=True, finite=False)
    _warn_if_y_up(v)
    scanner = _scanner_for(faces, v.shape[-2], extra_meshes, parts)
    moving = [_as_mesh(extra_meshes[i], f"extra_meshes[{i}]")[0] for i in scanner.dynamic]
    return scanner.scan(sensor, v, noise=noise, seed=seed, times=times, pose=pose, frame_index=frame_index,
                        cull=cull, reflectivity=reflectivity, motion_tolerance_m=motion_tolerance_m,
                        extra_vertices=moving)
