"""Chunk files: each finished sequence cached as one .npz (per-frame arrays, ragged crops,
metadata), the unit that --resume skips, --shard spreads and merge gathers."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from common.atomic import atomic_path
from common.errors import InputError
from common import layout
from simulate.config import SequencePlan

CHUNK_DIR = "chunks"


def chunk_path(out: Path, index: int) -> Path:
    return out / CHUNK_DIR / f"seq_{index:06d}.npz"


def save_chunk(path: Path, result: dict[str, Any]) -> None:
    arrays = {f"f_{k}": v for k, v in result["frames"].items()}
    for k, rows in result["ragged"].items():
        shape, dtype = layout.RAGGED_KEYS[k]
        rows = layout.Ragged.from_rows(rows, shape, dtype, f"{path}: ragged '{k}'")
        arrays[f"r_{k}"], arrays[f"o_{k}"] = rows.flat, rows.offsets
    arrays["meta"] = np.array(json.dumps(result["meta"], sort_keys=True))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


# Per-frame arrays every chunk holds (simulate.sequence); the padding (simulate.assembly) adds is_pad.
CHUNK_FRAME_KEYS = tuple(layout.OFFICIAL_KEYS) + ("seq_id", "frame_id", "distance", "sensor_height")


def load_chunk(path: Path, plan: SequencePlan | None = None) -> dict[str, Any]:
    """A sequence from its chunk file, checked before any of it is used.

    Chunks may come from other machines (merge), and their sequence name and frame
    numbers become paths of the release layout: a chunk must hold a valid sequence name
    (the sequence of `plan`, when given: its name, index and split) and whole, finite
    arrays of the layout's shapes.
    """
    def bad(field: str, expected: str, got: object) -> InputError:
        return InputError(f"{path}: field '{field}': expected {expected}, got {got}; "
                          "delete the chunk and run its simulation again with --resume")
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise ValueError("a single array, not an .npz archive")
        with z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: unreadable chunk file ({exc}); delete it and run its simulation "
                         "again with --resume") from None
    if not isinstance(meta, dict):
        raise bad("meta", "a JSON object", type(meta).__name__)
    layout.check_sequence_name(meta.get("name"), f"{path}: field 'meta.name'")
    for key in ("name", "index", "split") if plan is not None else ():
        if meta.get(key) != getattr(plan, key):
            raise bad(f"meta.{key}", f"{getattr(plan, key)!r} (sequence {plan.name} of this config)",
                      repr(meta.get(key)))
    for key in ("empty", "tilt_deg"):   # read by the summary
        if not isinstance(meta.get(key), (int, float)) or isinstance(meta.get(key), bool):
            raise bad(f"meta.{key}", "a number", repr(meta.get(key)))
    frames = {k[2:]: v for k, v in arrays.items() if k.startswith("f_")}
    missing = [k for k in CHUNK_FRAME_KEYS if k not in frames]
    if missing:
        raise bad("f_" + missing[0], "a per-frame array", "none")
    n = len(frames["pose"])
    for key, arr in frames.items():
        shape = layout.OFFICIAL_KEYS.get(key, layout.EXTRA_KEYS.get(key, (None,))[0])
        if shape is None:
            raise bad(f"f_{key}", "a per-frame array of the layout", "an unknown key")
        layout.check_rows(key, arr, shape, n, str(path))
    fid = frames["frame_id"]
    if fid.dtype.kind not in "iu" or np.any(fid < 0):
        raise bad("f_frame_id", "integers >= 0 (they name the release files)",
                  f"dtype {fid.dtype}" if fid.dtype.kind not in "iu" else int(fid.min()))
    ragged = {}
    for key, (shape, _) in layout.RAGGED_KEYS.items():
        flat, off = arrays.get(f"r_{key}"), arrays.get(f"o_{key}")
        if flat is None or off is None or flat.shape[1:] != shape:
            raise bad(f"r_{key}", f"rows of shape {shape} and their offsets o_{key}",
                      "none" if flat is None or off is None else f"shape {flat.shape}")
        if (off.shape != (n + 1,) or off.dtype.kind not in "iu" or off[0] != 0 or off[-1] != len(flat)
                or np.any(np.diff(off) < 0)):
            raise bad(f"o_{key}", f"{n + 1} increasing offsets from 0 to {len(flat)}", f"shape {off.shape}")
        ragged[key] = layout.Ragged(flat, off.astype(np.int64, copy=False))
    return {"frames": frames, "ragged": ragged, "meta": meta}


def remove_chunks(root: Path) -> None:
    """Delete the chunk files under `root`, and their folder once empty."""
    for p in sorted((root / CHUNK_DIR).glob("seq_*.npz")):
        p.unlink()
    if (root / CHUNK_DIR).is_dir() and not any((root / CHUNK_DIR).iterdir()):
        (root / CHUNK_DIR).rmdir()
