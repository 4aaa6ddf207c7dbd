"""Fixtures for tests that cross components: the real C++ worker driven from Python.
Helpers (scene and zone writers) are in testkit.py."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def worker() -> Path:
    path = Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))
    if not path.exists():
        pytest.fail(f"the C++ worker is not built: {path} (run make build)")
    return path
