"""The LiDAR simulator. Heavy parts (the ray caster) are imported lazily, so that
`common.layout`, the dataset contract, can be used on a machine without Embree."""

from __future__ import annotations

from typing import Any

_LAZY = {
    "load_sensor": "simulate.sensors",
    "Sensor": "simulate.sensors",
    "scan_mesh": "simulate.scan",
    "Scan": "simulate.scan",
    "Scanner": "simulate.scan",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'simulate' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
