"""Stage caching for the pipeline: each stage's output folder is named by a content hash
of its config and of the stages it consumes, so a rerun skips finished stages and a
changed setting reruns exactly the stages downstream of it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable


def content_hash(payload: Any) -> str:
    """A short, stable hash of a YAML/JSON-safe value."""
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


class StageCache:
    """Folders `<root>/<stage>-<hash>/` holding a stage's files and its `result.json`."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def folder(self, stage: str, key: str) -> Path:
        return self.root / f"{stage}-{key}"

    def done(self, stage: str, key: str) -> bool:
        return (self.folder(stage, key) / "result.json").is_file()

    def run(self, stage: str, key: str, fn: Callable[[Path], dict], log: Callable[[str], None] = print) -> dict:
        """Return the cached result of (stage, key), or run `fn(work_dir)` and cache it.

        `fn` works in a scratch folder that is renamed into place only when it returns,
        so an interrupted stage never looks finished. A stage that supports resuming
        finds its scratch folder again on the next run.
        """
        final = self.folder(stage, key)
        if self.done(stage, key):
            log(f"[{stage}] cached: {final}")
            return json.loads((final / "result.json").read_text())
        work = final.with_name(final.name + ".partial")
        work.mkdir(parents=True, exist_ok=True)
        log(f"[{stage}] running in {work}")
        t0 = time.perf_counter()
        result = dict(fn(work) or {})
        result.setdefault("seconds", round(time.perf_counter() - t0, 2))
        result = _relocate(result, work, final)
        (work / "result.json").write_text(json.dumps(result, indent=2, sort_keys=True, default=str))
        if final.exists():
            shutil.rmtree(final)
        os.replace(work, final)
        return result


def _relocate(result: Any, old: Path, new: Path) -> Any:
    """Paths a stage reported inside its scratch folder, rewritten to the final folder."""
    if isinstance(result, dict):
        return {k: _relocate(v, old, new) for k, v in result.items()}
    if isinstance(result, list):
        return [_relocate(v, old, new) for v in result]
    if isinstance(result, str) and result.startswith(str(old)):
        return str(new) + result[len(str(old)):]
    return result
