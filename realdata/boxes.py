"""Oriented 3D boxes (centre, size l/w/h, heading about +z) and person crops from them."""

from __future__ import annotations

import dataclasses
from dataclasses import field

import numpy as np

from common.config import choice, rng
from common.errors import InputError

# A person's box is some 0.3-2 m on a side. A corrupt label can give any size, and
# cropping with a 1e300 m box would keep the whole scan as one "pedestrian".
MAX_PERSON_BOX_SIDE_M = 10.0


@dataclasses.dataclass
class CropOptions:
    """How points are cut out of a scan around a labelled box.

    `margin` enlarges the box on every side except the bottom; with `ground_eps`
    set, points lower than the (unenlarged) box bottom + `ground_eps` are dropped
    as ground. `margin=0, ground_eps=None` is the strict in-box test.
    `frame="box"` subtracts the box centre (no rotation, so the sensor's viewing
    direction is kept); `frame="sensor"` leaves the points where the sensor saw them.
    """

    frame: str = field(default="box", metadata=choice("box", "sensor"))
    margin: float = field(default=0.1, metadata=rng(0.0, 1.0))
    ground_eps: float | None = field(default=0.05, metadata=rng(-0.5, 0.5))
    min_points: int = field(default=1, metadata=rng(1, None))
    min_length: int = field(default=1, metadata=rng(1, None))


def check_box(center: np.ndarray, size: np.ndarray, yaw: float, where: str,
              max_side_m: float = MAX_PERSON_BOX_SIDE_M) -> None:
    """Refuse a box with a non-finite value or a side outside (0, max_side_m]."""
    values = np.concatenate([np.ravel(center), np.ravel(size), [yaw]])
    if not np.all(np.isfinite(values)):
        raise InputError(f"{where}: box centre, size or heading is NaN or inf")
    size = np.asarray(size, dtype=np.float64)
    if np.any(size <= 0) or np.any(size > max_side_m):
        raise InputError(f"{where}: box size {size.tolist()} m; expected each side in (0, {max_side_m:g}] m")


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transform_points(points: np.ndarray, R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """R·p (+ t) for (N, 3) points.

    einsum instead of `points @ R.T`: a (N, 3) × (3, 3) product goes to multi-threaded
    OpenBLAS, which was measured 10× slower than einsum's own loop on a busy 2-core machine.
    """
    out = np.einsum("ij,nj->ni", R, points)
    return out if t is None else out + t


def to_box_frame(points: np.ndarray, center: np.ndarray, yaw: float) -> np.ndarray:
    """p' = Rz(-yaw) (p - c): coordinates along the box's length, width and height axes."""
    return transform_points(np.asarray(points, dtype=np.float64)[:, :3] - center, rot_z(-yaw))


def in_box_mask(points: np.ndarray, center: np.ndarray, size: np.ndarray, yaw: float,
                margin: float = 0.0, ground_eps: float | None = None) -> np.ndarray:
    """Boolean mask of the points inside the box (closed intervals)."""
    points = np.asarray(points)
    half = 0.5 * np.asarray(size, dtype=np.float64)
    bottom = -half[2] + ground_eps if ground_eps is not None else -half[2] - margin
    # A cheap pre-selection by the box's bounding circle keeps the rotation to a few points.
    reach = np.hypot(half[0], half[1]) + margin
    d = points[:, :3] - center
    near = np.flatnonzero((np.abs(d[:, 0]) <= reach) & (np.abs(d[:, 1]) <= reach)
                          & (d[:, 2] <= half[2] + margin) & (d[:, 2] >= bottom))
    local = to_box_frame(points[near], center, yaw)
    inside = ((np.abs(local[:, 0]) <= half[0] + margin) & (np.abs(local[:, 1]) <= half[1] + margin)
              & (local[:, 2] <= half[2] + margin) & (local[:, 2] >= bottom))
    mask = np.zeros(len(points), bool)
    mask[near[inside]] = True
    return mask


def crop(points: np.ndarray, center: np.ndarray, size: np.ndarray, yaw: float,
         opts: CropOptions) -> np.ndarray:
    """The xyz of the points in the (enlarged, ground-cut) box, in the frame `opts.frame`."""
    inside = np.asarray(points, dtype=np.float64)[in_box_mask(points, center, size, yaw,
                                                              opts.margin, opts.ground_eps), :3]
    return inside - center if opts.frame == "box" else inside


def horizontal_range(center: np.ndarray) -> np.ndarray:
    """Distance in the sensor's xy plane (the 'range' KITTI and Waymo tables quote)."""
    center = np.asarray(center, dtype=np.float64)
    return np.hypot(center[..., 0], center[..., 1])
