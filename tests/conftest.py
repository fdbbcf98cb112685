"""Shared fixtures: the real-data folder (skipped with a reason when absent) and a real local Ray cluster."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_data(subfolder: str = "") -> Path:
    """Path to `../shared/data/<subfolder>`; skips the calling test when it is absent."""
    path = SHARED_DATA / subfolder
    if not path.exists():
        pytest.skip(f"real data not available at {path}")
    return path


@pytest.fixture
def data_root() -> Path:
    return shared_data()


@pytest.fixture(scope="session")
def ray_cluster():
    """A real one-node Ray cluster (2 CPUs, no dashboard) started with `ray start` for the session; yields the
    running `LocalRayHead` (`.address` for `--ray`) and ends its processes, and only them, afterwards."""
    from gendrive.sim.ray_head import LocalRayHead

    with LocalRayHead(num_cpus=2) as head:
        yield head
