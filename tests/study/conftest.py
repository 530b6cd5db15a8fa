"""Helpers of the study tests: a spec written from text into the test's folder."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest


@pytest.fixture
def write_spec(tmp_path: Path) -> Callable[..., Path]:
    """Write a spec file into the test's folder; returns its path."""

    def write(text: str, name: str = "spec.toml") -> Path:
        path = tmp_path / name
        path.write_text(text, encoding="utf-8")
        return path

    return write


@pytest.fixture(autouse=True)
def _no_cluster_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """A study test runs where it says (this process, a local or its own cluster), not on a cluster a shell names."""
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
