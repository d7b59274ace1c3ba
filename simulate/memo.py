"""Values derived from an object, kept by the object's identity.

Per-frame and per-subject work reuses what depends only on a sensor, a noise setting, a
body's arrays or a clip's poses; deriving it again each time cost more than the work itself.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class ByIdentity(Generic[T]):
    """`build(obj)` for the last `size` objects, by id(obj). Each object is held beside its
    value, so no other object can take its id while it is cached; beyond `size` entries the
    oldest goes."""

    def __init__(self, size: int):
        self.size = size
        self._entries: dict[int, tuple[Any, T]] = {}

    def get(self, obj: Any, build: Callable[[Any], T], valid: Callable[[T], bool] | None = None) -> T:
        """The cached value of `obj`, or a new `build(obj)` where there is none or where
        `valid(value)` says the kept one no longer holds (an array changed in place)."""
        hit = self._entries.get(id(obj))
        if hit is not None and hit[0] is obj and (valid is None or valid(hit[1])):
            return hit[1]
        value = build(obj)
        self._entries[id(obj)] = (obj, value)
        while len(self._entries) > self.size:
            self._entries.pop(next(iter(self._entries)))
        return value
