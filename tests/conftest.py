"""Shared test fixtures.

Real third-party files live in ``../shared/fixtures`` (relative to the repository root) and are used in
place, never copied.  Tests that need them skip with a clear reason when that folder is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_FIXTURES = (REPO_ROOT / ".." / "shared" / "fixtures").resolve()

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def shared_fixtures() -> Path:
    """Path of the real fixture folder; skips the test when it is absent."""
    if not SHARED_FIXTURES.is_dir():
        pytest.skip(f"real fixtures not found at {SHARED_FIXTURES} (../shared/fixtures next to the repo)")
    return SHARED_FIXTURES


def fixture_path(*parts: str) -> Path:
    """A file under ../shared/fixtures, skipping the calling test when it does not exist."""
    p = SHARED_FIXTURES.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real fixture {p} not available")
    return p


@pytest.fixture(scope="module")
def one_torch_thread():
    """Torch on one thread for the module: two torch threads beside other busy processes on 2 cores are
    10-40x slower (measurements.md §6)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
