"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CONFIG_PATH = REPO / "etc" / "medport.yaml"


@pytest.fixture
def repo_config():
    """The project's etc/medport.yaml, loaded."""
    from medportd.config import load_config
    return load_config(CONFIG_PATH)
