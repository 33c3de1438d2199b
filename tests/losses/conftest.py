"""Inputs shared by the geometric loss tests (depth consistency, WCL, ICP): cameras, poses, depth maps; and the
``one_thread`` fixture of the Sinkhorn tests.

The inputs are plain functions rather than fixtures, because the tests' own helpers build on them; import them
with ``from tests.losses.conftest import ...``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import pytest
import torch


@pytest.fixture
def one_thread() -> Iterator[None]:
    """One intra-op thread (``pytestmark = pytest.mark.usefixtures("one_thread")``): on a small machine shared
    with other jobs, two OpenMP threads waiting for each other make (B, m, n) reductions 10-30x slower, and the
    results do not depend on the thread count."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# Rotation by +90 degrees about the optical axis: (X, Y, Z) -> (-Y, X, Z).
ROT_Z_90 = torch.tensor([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def intrinsics(
    batch: int, height: int, width: int, focal: float = 10.0, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """(B, 4, 4) intrinsics with a centred principal point ((W - 1) / 2, (H - 1) / 2)."""
    K = torch.eye(4, dtype=dtype)
    K[0, 0] = K[1, 1] = focal
    K[0, 2], K[1, 2] = (width - 1) / 2, (height - 1) / 2
    return K.expand(batch, 4, 4).clone()


def identity(batch: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(B, 4, 4) identity transforms."""
    return torch.eye(4, dtype=dtype).expand(batch, 4, 4).clone()


def random_depth(batch: int, height: int, width: int, seed: int) -> torch.Tensor:
    """(B, 1, H, W) depth in [5, 10] m: with focal 10 px, neighbouring rays are >= 0.5 m apart, >> sqrt(1e-3) m."""
    generator = torch.Generator().manual_seed(seed)
    return 5.0 + 5.0 * torch.rand(batch, 1, height, width, generator=generator)


def translations_both_ways(
    translations: Mapping[int, Sequence[float]],
    batch: int,
    dtype: torch.dtype = torch.float32,
    requires_grad: bool = False,
) -> dict[tuple[int, int], torch.Tensor]:
    """Poses ``{(0, f): T_f, (f, 0): T_f^-1}`` where ``T_f`` translates by ``translations[f]`` (no rotation).

    Args:
        translations: source frame id -> (tx, ty, tz) in metres.
        batch: batch size B.
        dtype: dtype of the (B, 4, 4) transforms.
        requires_grad: make every transform a leaf that requires grad.
    """
    poses = {}
    for f, translation in translations.items():
        T = identity(batch, dtype)
        T[:, :3, 3] = torch.tensor(translation, dtype=dtype)
        poses[(0, f)] = T
        poses[(f, 0)] = torch.linalg.inv(T)
    return {key: T.requires_grad_(requires_grad) for key, T in poses.items()}


def make_inputs(
    depths: Mapping[int, torch.Tensor], poses: Mapping[tuple[int, int], torch.Tensor], scale: int = 0
) -> tuple[dict, dict]:
    """Batch and outputs dicts following schema.py for one scale.

    The depth maps share one size, from which ``("K", scale)`` (``intrinsics``, the depths' dtype) and its
    inverse are made; ``poses`` maps ``(a, b)`` to ``("T", a, b)``.
    """
    any_depth = next(iter(depths.values()))
    batch_size, _, height, width = any_depth.shape
    K = intrinsics(batch_size, height, width, dtype=any_depth.dtype)
    batch = {("K", scale): K, ("inv_K", scale): torch.linalg.inv(K)}
    outputs = {("depth", f, scale): d for f, d in depths.items()}
    outputs.update({("T", a, b): T for (a, b), T in poses.items()})
    return batch, outputs
