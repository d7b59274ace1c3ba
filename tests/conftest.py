"""Suite-wide collection order."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Files holding a `slow` test run first, each file kept together (module fixtures are
    built once): `make test` hands whole files to its workers in this order, so the longest
    ones start at once instead of finishing alone on one core at the end."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)
