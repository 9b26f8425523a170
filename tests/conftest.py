import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    """Demonstrations go to a cache folder of the test session, never the user's."""
    monkeypatch.setenv("FLAPPY_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "flappy-cache"))


def constant_chunk(column_fn):
    """A numpy policy that aims every step of the chunk at ``column_fn(states)`` (B,)."""

    def policy(states):
        return np.repeat(np.asarray(column_fn(states), dtype=np.float32)[:, None], 20, axis=1)

    return policy


@pytest.fixture
def midpoint_policy():
    return constant_chunk(lambda s: (s[:, 1] + s[:, 2]) / 2)


@pytest.fixture
def upper_gap_policy():
    return constant_chunk(lambda s: s[:, 1])


@pytest.fixture
def lower_gap_policy():
    return constant_chunk(lambda s: s[:, 2])
