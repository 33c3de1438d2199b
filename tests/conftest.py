"""Shared pytest fixtures: small synthetic KITTI trees generated once per test session.

``synthetic_raw_root``: raw layout with KITTI's shape at a tiny size: 4 drives x 14 frames over two dates of two
image sizes, 2011_09_26 at 64x192 (drives 0001, 0003) and 2011_09_28 at 63x189 (0002, 0004); drives 0001/0002
train/val, 0003/0004 test, so every split mixes dates and sizes as the real ones do.
``synthetic_odom_root``: odometry layout, sequences 00-03 x 14 frames, each with its own size and calibration
(03 is the test sequence).
Both come from ``plgin_train.data.synthetic`` with seed 0; treat them as read-only.

``imagenet_cache`` (session-wide, automatic): ``TORCH_HOME`` points at a temporary torchvision cache that holds a
ResNet18 ``resnet18-f37072fd.pth`` (torchvision's random initialisation with seed 0 standing in for the ImageNet
weights), and ``PLGIN_TRAIN_OFFLINE=1``, so the configs with ``pretrained: imagenet`` build as on a user's
machine with a filled cache and no test ever downloads. Subprocesses inherit both.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import torch
import torchvision

from plgin_train.data.synthetic import generate_odom, generate_raw

SYNTHETIC_HEIGHT, SYNTHETIC_WIDTH, SYNTHETIC_FRAMES, SYNTHETIC_DRIVES = 64, 192, 14, 4
#: Dates (raw) and test drives of the session trees: every split meets two image sizes.
SYNTHETIC_DATES, SYNTHETIC_TEST_DRIVES = 2, 2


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
        n_dates=SYNTHETIC_DATES,
        n_test_drives=SYNTHETIC_TEST_DRIVES,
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


#: torchvision's file name of the ResNet18 ImageNet checkpoint (IMAGENET1K_V1).
RESNET18_FILE = "resnet18-f37072fd.pth"


@pytest.fixture(autouse=True)
def registries_restored() -> Iterator[None]:
    """Entries a test registers (a config's ``imports``, an example loss) are removed after it, with the modules
    that registered them, so that a later test sees the built-in registries and can import them again."""
    from plgin_train.registry import DATASETS, LOSSES, NETWORKS

    registries = (LOSSES, NETWORKS, DATASETS)
    before = [set(registry.names()) for registry in registries]
    yield
    for registry, names in zip(registries, before):
        for name in set(registry.names()) - names:
            module = getattr(registry.get(name), "__module__", None)
            registry.unregister(name)
            if module and not module.startswith("plgin_train."):
                for loaded in [m for m in sys.modules if m == module or m.startswith(module + ".")]:
                    del sys.modules[loaded]


@pytest.fixture(scope="session", autouse=True)
def imagenet_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The stand-in ResNet18 checkpoint in a temporary torchvision cache (module docstring); returns its path."""
    torch_home = tmp_path_factory.mktemp("torch_home")
    path = torch_home / "hub" / "checkpoints" / RESNET18_FILE
    path.parent.mkdir(parents=True)
    generator_state = torch.get_rng_state()
    torch.manual_seed(0)
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), path)
    torch.set_rng_state(generator_state)
    saved = {key: os.environ.get(key) for key in ("TORCH_HOME", "PLGIN_TRAIN_OFFLINE")}
    os.environ["TORCH_HOME"], os.environ["PLGIN_TRAIN_OFFLINE"] = str(torch_home), "1"
    yield path
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
