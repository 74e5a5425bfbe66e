"""Fixtures shared by the whole suite."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: Real recordings from public datasets live beside the repository, never inside it.
SHARED_DATA = Path(
    os.environ.get("STREAMREC_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data``; tests that need it skip, saying why, where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(
            f"real recordings not found at {SHARED_DATA} (set STREAMREC_SHARED_DATA to the "
            "shared/data folder to run the tests on real data)"
        )
    return SHARED_DATA
