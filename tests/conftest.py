"""Shared pytest fixtures for the fdid and firmware_sim test suites."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root (the folder holding pyproject.toml)."""
    return Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def shared_real_dir(repo_root: Path) -> Path:
    """``../shared/data/real``: real logs, read in place; skips the test where it is absent."""
    path = Path(repo_root).parent / "shared" / "data" / "real"
    if not path.is_dir():
        pytest.skip("../shared/data/real not present (real logs are read in place, never copied)")
    return path
