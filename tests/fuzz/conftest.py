"""The fault tests run only when selected: ``pytest -m faults`` (they take minutes)."""

import pytest


def pytest_collection_modifyitems(config, items):
    if "faults" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="fault tests run with -m faults (and in benchmarks: --stage hostile_input)")
    for item in items:
        if "faults" in item.keywords:
            item.add_marker(skip)
