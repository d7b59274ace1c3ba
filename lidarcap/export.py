"""Export scans and bodies for viewers: PLY sequences, and a Rerun recording (.rrd) when
`rerun-sdk` is installed (the [rerun] extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lidarcap.atomic import atomic_path, write_bytes
from lidarcap.errors import InputError


def mesh_ply_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """A binary PLY mesh: float vertices and uchar-counted int faces (what MeshLab/Open3D read)."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.ascontiguousarray(faces, dtype="<i4")
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\n"
              f"property float y\nproperty float z\nelement face {len(f)}\n"
              "property list uchar int vertex_indices\nend_header\n").encode("ascii")
    rows = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"] = 3
    rows["i"] = f
    return header + v.tobytes() + rows.tobytes()


def load_frames(data: str | Path, predictions: str | Path | None, frames: slice, body) -> list[dict]:
    """Per frame: scan points, ground-truth vertices and, with predictions, predicted vertices."""
    from simulate.layout import frame_points, read_split

    keys = ["pose", "shape", "trans", "point_clouds", "points_num"]
    arrays = read_split(data, keys)
    n = len(arrays["pose"])
    pred = None
    if predictions is not None:
        pred = np.load(predictions)["pred_pose"]
        if len(pred) < n:
            raise InputError(f"{predictions}: {len(pred)} predicted frames for {n} frames in {data}")
    idx = range(n)[frames]
    if not len(idx):
        raise InputError(f"--frames selects no frame of the {n} in {data}")
    gt = body.forward(arrays["pose"][idx], arrays["shape"][idx], arrays["trans"][idx])
    pr = body.forward(pred[idx], arrays["shape"][idx], arrays["trans"][idx]) if pred is not None else None
    out = []
    for k, i in enumerate(idx):
        item = {"index": i, "points": frame_points(arrays["point_clouds"][i], arrays["points_num"][i]),
                "gt": gt.vertices[k]}
        if pr is not None:
            item["pred"] = pr.vertices[k]
        out.append(item)
    return out


def export_ply(frames: list[dict], faces: np.ndarray, out: str | Path) -> list[Path]:
    from simulate.release import ply_bytes

    out = Path(out)
    written = []
    for fr in frames:
        name = f"{fr['index']:06d}"
        written.append(out / "scan" / f"{name}.ply")
        write_bytes(written[-1], ply_bytes(fr["points"]))
        for key in ("gt", "pred"):
            if key in fr:
                written.append(out / key / f"{name}.ply")
                write_bytes(written[-1], mesh_ply_bytes(fr[key], faces))
    return written


def export_rerun(frames: list[dict], faces: np.ndarray, path: str | Path, fps: float = 10.0) -> Path:
    try:
        import rerun as rr
    except ImportError:
        raise InputError("--rerun needs the rerun-sdk package: pip install -e '.[rerun]'") from None
    path = Path(path)
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream("lidarcap-synth")
        rec.save(str(tmp))
        for fr in frames:
            rec.set_time("frame", sequence=int(fr["index"]))
            rec.set_time("time", duration=fr["index"] / fps)
            rec.log("scan", rr.Points3D(fr["points"], radii=0.02, colors=[20, 20, 20]))
            rec.log("body/gt", rr.Mesh3D(vertex_positions=fr["gt"], triangle_indices=faces,
                                         albedo_factor=[180, 185, 200]))
            if "pred" in fr:
                rec.log("body/pred", rr.Mesh3D(vertex_positions=fr["pred"], triangle_indices=faces,
                                               albedo_factor=[240, 150, 60]))
        rec.flush()
        rec.disconnect()
    return path
