"""Export scans and bodies for viewers: PLY sequences, and a Rerun recording (.rrd) when
`rerun-sdk` is installed (the [rerun] extra)."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np

from common.atomic import atomic_path, write_bytes
from common.errors import InputError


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


def parse_frames(text: str) -> slice:
    """`START:STOP` (either may be left out, negatives count from the end) as a slice."""
    found = re.fullmatch(r"\s*(-?\d+)?\s*:\s*(-?\d+)?\s*", text)
    if not found:
        raise InputError(f"--frames: expected START:STOP with whole numbers (e.g. 0:32 or 100:), got {text!r}")
    start, stop = (None if g is None else int(g) for g in found.groups())
    return slice(start, stop)


_NPZ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile)


def load_predictions(path: str | Path) -> np.ndarray:
    """`pred_pose` (F, 72) of a predictions.npz written by `lidarcap evaluate`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: predictions file not found")
    try:
        npz = np.load(path, allow_pickle=False)
    except _NPZ_ERRORS as exc:
        raise InputError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise InputError(f"{path}: expected an .npz archive (predictions.npz of `lidarcap evaluate`), "
                         f"got a single array")
    with npz:
        if "pred_pose" not in npz.files:
            raise InputError(f"{path}: key 'pred_pose' is missing (it holds {sorted(npz.files)}); expected "
                             f"the predictions.npz of `lidarcap evaluate`")
        try:
            pred = npz["pred_pose"]
        except _NPZ_ERRORS as exc:   # a damaged member, or objects that would need unpickling
            raise InputError(f"{path}: 'pred_pose' is unreadable ({type(exc).__name__}: {exc})") from None
    if pred.ndim != 2 or pred.shape[1] != 72 or pred.dtype.kind not in "iuf":
        raise InputError(f"{path}: 'pred_pose': expected numbers of shape (frames, 72), got shape "
                         f"{pred.shape} of dtype {pred.dtype}")
    bad = np.flatnonzero(~np.isfinite(pred).all(axis=1))
    if len(bad):
        raise InputError(f"{path}: 'pred_pose': NaN or inf at frame {int(bad[0])}")
    return pred


def load_frames(data: str | Path, predictions: str | Path | None, frames: slice, body) -> list[dict]:
    """Per frame: scan points (none where `points_num` is 0), ground-truth vertices and, with
    predictions, predicted vertices."""
    from common.layout import NUM_POINTS, frame_points, read_split

    keys = ["pose", "shape", "trans", "point_clouds", "points_num"]
    arrays = read_split(data, keys)
    n = len(arrays["pose"])
    pred = None
    if predictions is not None:
        pred = load_predictions(predictions)
        if len(pred) < n:
            raise InputError(f"{predictions}: {len(pred)} predicted frames for {n} frames in {data}")
    idx = range(n)[frames]
    if not len(idx):
        raise InputError(f"--frames selects no frame of the {n} in {data}")
    counts = arrays["points_num"]
    bad = np.flatnonzero((counts < 0) | (counts > NUM_POINTS) | (counts != np.round(counts)))
    if len(bad):
        raise InputError(f"{data}: dataset 'points_num': expected an integer in [0, {NUM_POINTS}], "
                         f"got {counts[bad[0]]} at frame {int(bad[0])}")
    gt = body.forward(arrays["pose"][idx], arrays["shape"][idx], arrays["trans"][idx])
    pr = body.forward(pred[idx], arrays["shape"][idx], arrays["trans"][idx]) if pred is not None else None
    out = []
    for k, i in enumerate(idx):
        # A frame that scanned nothing still holds a filled-in cloud; it shows no points.
        points = frame_points(arrays["point_clouds"][i], counts[i])
        item = {"index": i, "points": points, "gt": gt.vertices[k]}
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
