"""Shared pytest fixtures: small synthetic KITTI trees generated once per test session.

``synthetic_raw_root``: raw layout, 3 drives x 14 frames at 64x192 (drives 0001/0002 train/val, 0003 test).
``synthetic_odom_root``: odometry layout, sequences 00-02 x 14 frames at 64x192 (02 is the test sequence).
Both come from ``plgin_train.data.synthetic`` with seed 0; treat them as read-only.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from plgin_train.data.synthetic import generate_odom, generate_raw

SYNTHETIC_HEIGHT, SYNTHETIC_WIDTH, SYNTHETIC_FRAMES, SYNTHETIC_DRIVES = 64, 192, 14, 3


@pytest.fixture(scope="session")
def synthetic_raw_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root of a synthetic KITTI raw tree (``<root>/2011_09_26/...``, ``<root>/splits``, ``<root>/synthetic_gt``)."""
    return generate_raw(
        tmp_path_factory.mktemp("synthetic_raw"),
        height=SYNTHETIC_HEIGHT,
        width=SYNTHETIC_WIDTH,
        n_drives=SYNTHETIC_DRIVES,
        n_frames=SYNTHETIC_FRAMES,
        seed=0,
        workers=2,
        progress=False,
    )


@pytest.fixture(scope="session")
def synthetic_odom_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root of a synthetic KITTI odometry tree (``<root>/sequences``, ``<root>/poses``, ``<root>/splits``)."""
    return generate_odom(
        tmp_path_factory.mktemp("synthetic_odom"),
        height=SYNTHETIC_HEIGHT,
        width=SYNTHETIC_WIDTH,
        n_sequences=SYNTHETIC_DRIVES,
        n_frames=SYNTHETIC_FRAMES,
        seed=0,
        workers=2,
        progress=False,
    )
