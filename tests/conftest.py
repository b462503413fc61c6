"""Shared test fixtures: where the real data lives (../shared/data beside the repository)."""

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def bvh_dir() -> Path:
    """The CMU mocap BVH clips; skips when ../shared/data is absent (a user's clone)."""
    path = SHARED_DATA / "bvh"
    if not path.is_dir():
        pytest.skip(f"real BVH data not found at {path} (../shared/data/bvh beside the "
                    f"repository); these tests need it")
    return path
