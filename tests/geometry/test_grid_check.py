"""warp_image refuses a NaN sampling grid, naming the input it came from, and lets infinite coordinates through."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from plgin_train.geometry.camera import NonFiniteGridError, check_grid, warp_image


def _scene() -> tuple[torch.Tensor, ...]:
    source = torch.rand(2, 3, 6, 8)
    depth = torch.full((2, 1, 6, 8), 2.0)
    K = torch.tensor([[4.0, 0, 3.5, 0], [0, 4, 2.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]).expand(2, 4, 4).clone()
    return source, depth, torch.eye(4).expand(2, 4, 4).clone(), K, torch.linalg.inv(K)


@pytest.mark.parametrize("name", ["T_target_to_source", "depth", "K"])
def test_nan_input_raises_naming_it(name: str) -> None:
    """A NaN in the pose translation, one depth value or fx makes grid coordinates NaN; on the CPU grid_sample
    with border padding would turn them into finite samples and crash in backward."""
    source, depth, T, K, inv_K = _scene()
    if name == "T_target_to_source":
        T[1, 0, 3] = float("nan")
    elif name == "depth":
        depth[0, 0, 2, 3] = float("nan")
    else:
        K[0, 0, 0] = float("nan")
    with pytest.raises(NonFiniteGridError, match=f"warp_image: NaN in the sampling grid, from non-finite {name}$"):
        warp_image(source, depth, T, K, inv_K)


def test_check_grid_lets_infinite_coordinates_through() -> None:
    """An infinite coordinate (a finite point on the camera plane, overflowing in low precision) is clamped
    by grid_sample like any outside point, forward and backward finite, so it is not an error; a NaN from
    finite inputs is reported as such."""
    grid = torch.zeros(1, 2, 3, 2)
    grid[0, 1, 2, 0] = float("inf")
    check_grid(grid, "test", {"x": torch.ones(1)})
    source = torch.rand(1, 1, 4, 5, requires_grad=True)
    sampled = F.grid_sample(source, grid.requires_grad_(), padding_mode="border", align_corners=True)
    sampled.sum().backward()
    assert torch.isfinite(sampled).all() and torch.isfinite(source.grad).all()
    grid = torch.zeros(1, 2, 3, 2)
    grid[0, 0, 0, 1] = float("nan")
    with pytest.raises(NonFiniteGridError, match=r"test: NaN in the sampling grid, from finite inputs \(0 / 0"):
        check_grid(grid, "test", {"x": torch.ones(1)})
