"""Real-data readers: one reader class per source, looked up by name.

Every reader takes the dataset root as its first argument, has a `sequences()`
generator of `CropSequence` and a `summary` of what it skipped. Modules are
imported on lookup so that listing the names costs nothing.
"""

from __future__ import annotations

import importlib

from common.errors import InputError

# name → (module, class)
_READERS = {
    "lidarhuman26m": ("realdata.lidarhuman26m", "LiDARHuman26M"),
    "kitti": ("realdata.kitti", "KittiObject"),
    "kitti-tracking": ("realdata.kitti", "KittiTracking"),
    "waymo": ("realdata.waymo", "WaymoV2"),
}


def dataset_names() -> list[str]:
    return list(_READERS)


def reader_class(name: str) -> type:
    """The reader class registered under `name`."""
    if name not in _READERS:
        raise InputError(f"unknown dataset {name!r}; expected one of {dataset_names()}")
    module, cls = _READERS[name]
    return getattr(importlib.import_module(module), cls)
