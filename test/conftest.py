"""Marks each test by its folder: unit (no ROS, seconds), physics (MODEL.md §8 known answers,
tens of seconds), integration (ROS nodes and processes). `pytest -m unit` runs the first alone."""

from pathlib import Path

import pytest

KINDS = ("unit", "physics", "integration")


def pytest_configure(config: pytest.Config) -> None:
    for kind in KINDS:
        config.addinivalue_line("markers", f"{kind}: a test in test/{kind}")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        folder = Path(str(item.fspath)).parent.name
        if folder in KINDS:
            item.add_marker(folder)
