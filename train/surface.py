"""Exact distances from points to a triangle mesh, in numpy.

`closest_on_triangles` is the closest point of each (point, triangle) pair by
Voronoi regions of the triangle (vertex, edge or face). `point_mesh_distance`
searches only the triangles that can be nearest: the distance to the nearest
vertex bounds the answer from above, so a triangle whose centroid lies further
than that bound plus the triangle's own radius cannot hold the nearest point.
The result is the exact minimum over all triangles, without an R-tree.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from common.errors import InputError


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points (M, 3) on triangles (a, b, c) (M, 3 each) to points p (M, 3)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = p - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    out = np.empty_like(p)
    done = np.zeros(len(p), bool)

    def put(sel: np.ndarray, value: np.ndarray) -> None:
        sel = sel & ~done
        out[sel] = value[sel]
        done[sel] = True

    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), a)
        put((d3 >= 0) & (d4 <= d3), b)
        put((d6 >= 0) & (d5 <= d6), c)
        t = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + t[:, None] * ab)
        t = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + t[:, None] * ac)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + t[:, None] * (c - b))
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        put(np.ones(len(p), bool), a + v[:, None] * ab + w[:, None] * ac)
    return out


def point_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                        chunk: int = 200_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance (N,) of each point to the mesh surface, the nearest face (N,) and the
    closest surface point (N, 3)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"point_mesh_distance: expected vertices (V, 3) and faces (F, 3), got "
                         f"{v.shape} and {f.shape}")
    if len(p) == 0:
        return np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3))
    tri = v[f]
    centroid = tri.mean(1)
    radius = float(np.linalg.norm(tri - centroid[:, None], axis=-1).max())
    upper, _ = cKDTree(v).query(p)
    cand = cKDTree(centroid).query_ball_point(p, upper + radius * (1 + 1e-9) + 1e-12)
    pi = np.repeat(np.arange(len(p)), [len(c) for c in cand])
    fi = np.concatenate([np.asarray(c, dtype=np.int64) for c in cand])
    best = np.full(len(p), np.inf)
    best_f = np.zeros(len(p), np.int64)
    best_q = np.zeros((len(p), 3))
    for s in range(0, len(pi), chunk):
        ps, fs = pi[s:s + chunk], fi[s:s + chunk]
        t = tri[fs]
        q = closest_on_triangles(p[ps], t[:, 0], t[:, 1], t[:, 2])
        d = np.linalg.norm(p[ps] - q, axis=-1)
        # Per point, the smallest candidate of this chunk: sort by (point, distance).
        order = np.lexsort((d, ps))
        first = np.ones(len(order), bool)
        first[1:] = ps[order][1:] != ps[order][:-1]
        sel = order[first]
        better = d[sel] < best[ps[sel]]
        idx = ps[sel][better]
        best[idx], best_f[idx], best_q[idx] = d[sel][better], fs[sel][better], q[sel][better]
    return best, best_f, best_q
