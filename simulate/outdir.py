"""The output folder of a simulation: the files that record a run in it (the config, run.json,
a shard's manifest, the completion manifest) and the checks that a new run, --resume and
merge make on them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from common.atomic import LOCK_NAME, write_text
from common.errors import InputError
from simulate.chunks import remove_chunks
from simulate.config import SimulateConfig, config_text

CONFIG_NAME = "simulate_config.yaml"
RUN_NAME = "run.json"
SHARD_MANIFEST = "shard.json"
COMPLETE_MANIFEST = "complete.json"


def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: unreadable ({exc})") from None


def check_empty(out: Path) -> None:
    # A lock file alone is what a run killed while starting leaves.
    if out.exists() and (not out.is_dir() or any(p.name != LOCK_NAME for p in out.iterdir())):
        raise InputError(f"{out}: exists and is not empty; choose an empty or new --out")


def check_out(out: Path, digest: str, shard: tuple[int, int], resume: bool) -> None:
    """Refuse an `out` that holds anything but a run of the same inputs and shard, continued with `resume`."""
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out must be a directory, not a file")
    run = out / RUN_NAME
    if not run.is_file():
        check_empty(out)
        return
    if not resume:
        raise InputError(f"{out}: already holds a simulation; pass --resume to continue it "
                         "or choose an empty --out")
    stored = read_json(run)
    if not isinstance(stored, dict):
        raise InputError(f"{run}: expected a JSON object with 'digest' and 'shard', got {type(stored).__name__}")
    if stored.get("digest") != digest:
        raise InputError(f"{out}: was started with a different config or input files; "
                         "--resume needs the same ones (or choose an empty --out)")
    if stored.get("shard") != list(shard):
        raise InputError(f"{out}: was started as shard {stored.get('shard')}, not {list(shard)}")


def record_run(folder: Path, cfg: SimulateConfig, digest: str, shard: tuple[int, int]) -> None:
    """The config and run.json, which identify the run that `folder` holds."""
    write_text(folder / CONFIG_NAME, config_text(cfg))
    write_text(folder / RUN_NAME, json.dumps({"digest": digest, "shard": list(shard)}))


def finished(out: Path) -> dict | None:
    """The summary of the finished run in `out` ({} when it wrote none), or None."""
    if not (out / COMPLETE_MANIFEST).is_file():
        return None
    return read_json(out / "summary.json") if (out / "summary.json").is_file() else {}


def finish(cfg: SimulateConfig, out: Path, digest: str, chunk_roots: list[Path]) -> None:
    """Mark the run in `out` complete and drop the chunks under `chunk_roots` unless they are kept."""
    write_text(out / COMPLETE_MANIFEST, json.dumps({"digest": digest}))
    if not cfg.output.keep_chunks:
        for root in chunk_roots:
            remove_chunks(root)


def record_shard(out: Path, digest: str, shard: tuple[int, int], sequences: list[int]) -> dict:
    """The manifest of a finished shard (what merge reads back), written and returned."""
    manifest = {"digest": digest, "shard": list(shard), "sequences": sequences}
    write_text(out / SHARD_MANIFEST, json.dumps(manifest))
    return manifest


def shard_manifest(shard_dir: Path) -> dict:
    """The manifest of a finished shard, checked."""
    path = shard_dir / SHARD_MANIFEST
    if not path.is_file():
        raise InputError(f"{shard_dir}: not a finished shard (no {SHARD_MANIFEST}); run it to the end "
                         "with --resume first")
    m = read_json(path)

    def whole(x: object) -> bool:
        return isinstance(x, int) and not isinstance(x, bool) and x >= 0
    if not (isinstance(m, dict) and isinstance(m.get("digest"), str)
            and isinstance(m.get("shard"), list) and len(m["shard"]) == 2 and all(map(whole, m["shard"]))
            and m["shard"][0] < m["shard"][1]
            and isinstance(m.get("sequences"), list) and all(map(whole, m["sequences"]))):
        raise InputError(f"{path}: expected {{\"digest\": text, \"shard\": [i, N], \"sequences\": [index, ...]}} "
                         "as `simulate --shard` writes it")
    return m
