"""Shared fixtures: a fixed-seed generator and a non-interactive matplotlib backend."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
import pytest


@pytest.fixture
def rng():
    """A generator with a fixed seed, so every test is reproducible."""
    return np.random.default_rng(20210306)
