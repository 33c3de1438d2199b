"""Shared pytest fixtures: small synthetic KITTI trees generated once per test session.

``synthetic_raw_root``: raw layout, 3 drives x 14 frames at 64x192 (drives 0001/0002 train/val, 0003 test).
``synthetic_odom_root``: odometry layout, sequences 00-02 x 14 frames at 64x192 (02 is the test sequence).
Both come from ``plgin_train.data.synthetic`` with seed 0; treat them as read-only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pytest

from plgin_train.data.synthetic import generate_odom, generate_raw

SYNTHETIC_HEIGHT, SYNTHETIC_WIDTH, SYNTHETIC_FRAMES, SYNTHETIC_DRIVES = 64, 192, 14, 3


def _generate_small(generate: Callable[..., Path], root: Path, count_name: str) -> Path:
    """One session tree of the shared small size, with seed 0; ``count_name`` is the generator's count keyword."""
    return generate(
        root,
        height=SYNTHETIC_HEIGHT,
        width=SYNTHETIC_WIDTH,
        n_frames=SYNTHETIC_FRAMES,
        seed=0,
        workers=2,
        progress=False,
        **{count_name: SYNTHETIC_DRIVES},
    )


@pytest.fixture(scope="session")
def synthetic_raw_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root of a synthetic KITTI raw tree (``<root>/2011_09_26/...``, ``<root>/splits``, ``<root>/synthetic_gt``)."""
    return _generate_small(generate_raw, tmp_path_factory.mktemp("synthetic_raw"), "n_drives")


@pytest.fixture(scope="session")
def synthetic_odom_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root of a synthetic KITTI odometry tree (``<root>/sequences``, ``<root>/poses``, ``<root>/splits``)."""
    return _generate_small(generate_odom, tmp_path_factory.mktemp("synthetic_odom"), "n_sequences")
