"""Quick orthographic mesh renders with matplotlib, for previews a person can look at.

Triangles are drawn back to front (painter's algorithm) with Lambert shading; good
enough for checking poses, not for publication.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from PIL import Image  # noqa: E402

from common.atomic import atomic_path  # noqa: E402
from common.figures import png_bytes  # noqa: E402

# (screen right, screen up) in SMPL's frame: Y up, body facing +Z, +X = subject's left.
SMPL_VIEWS = {
    "front": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "side": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "top": ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
}
# The same views in the LiDAR frame (x forward, y left, z up), seen from the sensor.
SENSOR_VIEWS = {
    "front": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "side": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0)),
}


def project(points: np.ndarray, view: str | tuple, views: dict = SMPL_VIEWS) -> tuple[np.ndarray, np.ndarray]:
    """Screen coordinates (N, 2) and depth towards the viewer (N,)."""
    right, up = (np.asarray(v, float) for v in (views[view] if isinstance(view, str) else view))
    toward = np.cross(right, up)
    return np.stack([points @ right, points @ up], axis=-1), points @ toward


def draw_mesh(ax, vertices: np.ndarray, faces: np.ndarray, view: str | tuple = "front",
              color: Sequence[float] = (0.75, 0.78, 0.85), views: dict = SMPL_VIEWS,
              alpha: float = 1.0) -> None:
    """Draw a shaded mesh on matplotlib axes (orthographic, equal aspect)."""
    xy, depth = project(vertices, view, views)
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
    right, up = (np.asarray(v, float) for v in (views[view] if isinstance(view, str) else view))
    light = np.cross(right, up) + 0.5 * up
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.abs(normals @ light)
    order = np.argsort(depth[faces].mean(axis=1))
    colors = np.clip(np.asarray(color)[None] * shade[order, None], 0, 1)
    ax.add_collection(PolyCollection(xy[faces[order]], facecolors=colors, edgecolors="none",
                                     alpha=alpha, antialiased=False))
    ax.set_aspect("equal")
    ax.autoscale_view()


def draw_points(ax, points: np.ndarray, view: str | tuple = "front", views: dict = SMPL_VIEWS,
                color="crimson", size: float = 4.0, **kw) -> None:
    xy, _ = project(points, view, views)
    ax.scatter(xy[:, 0], xy[:, 1], s=size, c=color, linewidths=0, **kw)
    ax.set_aspect("equal")


def render_body_views(vertices: np.ndarray, faces: np.ndarray, path: str | Path,
                      views: Sequence[str] = ("front", "side"), title: str | None = None,
                      joints: np.ndarray | None = None, parents: np.ndarray | None = None) -> Path:
    """Front and side views of one or more posed meshes (F frames in a row) to a PNG."""
    vertices = np.asarray(vertices)
    frames = vertices[None] if vertices.ndim == 2 else vertices
    fig, axes = plt.subplots(len(views), len(frames), figsize=(2.2 * len(frames) + 0.5, 3.2 * len(views)),
                             squeeze=False)
    for c, verts in enumerate(frames):
        for r, view in enumerate(views):
            ax = axes[r, c]
            draw_mesh(ax, verts, faces, view)
            if joints is not None and parents is not None:
                jt = joints[c] if joints.ndim == 3 else joints
                xy, _ = project(jt, view)
                for j, p in enumerate(parents):
                    if p >= 0:
                        ax.plot(xy[[p, j], 0], xy[[p, j], 1], "-", color="tab:red", lw=1)
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(view)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path


def render_body_gif(vertices: np.ndarray, faces: np.ndarray, path: str | Path, frame_ms: float,
                    title: str) -> Path:
    """Front and side views of posed meshes (T, V, 3) to an animated GIF, one frame each.

    Every frame shares one fixed world window, so travel shows.
    """
    views = ("front", "side")
    limits = []
    for view in views:
        xy, _ = project(vertices.reshape(-1, 3), view)
        lo, hi = xy.min(0) - 0.1, xy.max(0) + 0.1
        limits.append((lo, hi))
    images = []
    for k, verts in enumerate(vertices):
        fig, axes = plt.subplots(1, 2, figsize=(6, 4), squeeze=False)
        for ax, view, (lo, hi) in zip(axes[0], views, limits):
            draw_mesh(ax, verts, faces, view)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(view, fontsize=8)
        fig.suptitle(f"{title}  [{k + 1}/{len(vertices)}]", fontsize=8)
        images.append(Image.open(io.BytesIO(png_bytes(fig, dpi=70))).convert("P", palette=Image.ADAPTIVE))
    path = Path(path)
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(round(frame_ms)), loop=0)
    return path
