"""Suite-wide collection order."""

from __future__ import annotations

import pytest


def _expected_seconds(item: pytest.Item) -> float:
    slow = item.get_closest_marker("slow")
    return 0.0 if slow is None else float(slow.kwargs.get("seconds", 1.0))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Files holding `slow` tests first, the longest (`slow(seconds=N)`) first, each file
    kept together (module fixtures built once): `make test` hands whole files to its
    workers in this order, so the longest start at once instead of finishing alone on one
    core at the end."""
    longest: dict = {}
    for item in items:
        longest[item.path] = max(longest.get(item.path, 0.0), _expected_seconds(item))
    items.sort(key=lambda item: -longest[item.path])
