"""Cut the person out of a scan, like LiDARHuman26M's "segment" folder.

`ideal` keeps the points whose geometry label is the subject's (0). `cluster`
does what a real pipeline does without labels: remove the ground (points close
to a known plane, or to a RANSAC plane fit), group what is left by Euclidean
clustering (single linkage within `tolerance`, as PCL's EuclideanClusterExtraction)
and keep the cluster nearest the expected position (a tracker's prediction; the
simulator passes the true pelvis).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.config import choice, rng


@dataclass
class SegmentConfig:
    rule: str = field(default="ideal", metadata=choice("ideal", "cluster"))
    # Ground removal: 'height' uses the known ground plane, 'plane' fits one (RANSAC).
    ground: str = field(default="height", metadata=choice("height", "plane"))
    ground_threshold: float = field(default=0.15, metadata=rng(0.0, 5.0))
    tolerance: float = field(default=0.4, metadata=rng(0.01, 10.0))
    min_points: int = field(default=3, metadata=rng(1, 100000))
    # A cluster whose centroid lies farther than this from the expected position is not the person.
    max_offset: float = field(default=1.5, metadata=rng(0.0, 100.0))
    ransac_iterations: int = field(default=100, metadata=rng(1, 100000))
    # Largest angle between a fitted ground normal and the expected up direction.
    max_ground_tilt_deg: float = field(default=30.0, metadata=rng(0.0, 90.0))


def fit_plane(points: np.ndarray, up: np.ndarray, gen: np.random.Generator, iterations: int,
              threshold: float, max_tilt_deg: float) -> tuple[np.ndarray, float] | None:
    """RANSAC plane n·x + d = 0 with n within max_tilt of `up`, refined by least squares on its inliers."""
    n_pts = len(points)
    if n_pts < 3:
        return None
    cos_max = np.cos(np.deg2rad(max_tilt_deg))
    best, best_count = None, 0
    for _ in range(iterations):
        a, b, c = points[gen.choice(n_pts, 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm
        if n @ up < 0:
            n = -n
        if n @ up < cos_max:
            continue
        count = int(np.count_nonzero(np.abs(points @ n - n @ a) < threshold))
        if count > best_count:
            best, best_count = (n, -float(n @ a)), count
    if best is None:
        return None
    n, d = best
    inl = points[np.abs(points @ n + d) < threshold]
    centroid = inl.mean(axis=0)
    if len(inl) >= 3:
        # The normal of the least-squares plane is the direction of least spread.
        n_ls = np.linalg.svd(inl - centroid, full_matrices=False)[2][-1]
        n = n_ls if n_ls @ up >= 0 else -n_ls
    return n, -float(n @ centroid)


def euclidean_clusters(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Cluster id per point: connected components of the graph of pairs closer than `tolerance`."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(tolerance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def crop_person(points: np.ndarray, labels: np.ndarray, cfg: SegmentConfig, *,
                expected: np.ndarray, ground: tuple[np.ndarray, float],
                gen: np.random.Generator) -> np.ndarray:
    """Indices of the scan points taken as the person.

    `expected` is the expected person position (sensor frame); `ground` the
    known ground plane (unit normal n pointing up, d with n·x + d = 0), which
    the `plane` mode only uses as the expected up direction.
    """
    if cfg.rule == "ideal":
        return np.flatnonzero(labels == 0)
    n, d = ground
    if cfg.ground == "plane":
        fit = fit_plane(points, n, gen, cfg.ransac_iterations, cfg.ground_threshold, cfg.max_ground_tilt_deg)
        if fit is not None:
            n, d = fit
    keep = np.flatnonzero(points @ n + d > cfg.ground_threshold)
    if len(keep) == 0:
        return keep
    ids = euclidean_clusters(points[keep], cfg.tolerance)
    counts = np.bincount(ids)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, ids, points[keep])
    centroids = sums / counts[:, None]
    # Distance measured along the ground plane: a pipeline's expected position is a box on the ground.
    offset = centroids - expected
    offset -= np.outer(offset @ n, n)
    dist = np.linalg.norm(offset, axis=1)
    dist[counts < cfg.min_points] = np.inf
    best = int(np.argmin(dist))
    if not np.isfinite(dist[best]) or dist[best] > cfg.max_offset:
        return np.zeros(0, dtype=np.int64)
    return keep[ids == best]
