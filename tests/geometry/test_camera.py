"""Tests of plgin_train.geometry.camera against hand-derivable pinhole geometry."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from plgin_train.geometry.camera import (
    backproject,
    pixel_grid,
    pixels_to_grid,
    project,
    transform_points,
    warp_image,
)


def intrinsics(fx: float, fy: float, cx: float, cy: float, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(1, 4, 4) homogeneous intrinsics [[K3, 0], [0, 1]]."""
    K = torch.eye(4, dtype=dtype)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = fx, fy, cx, cy
    return K.unsqueeze(0)


def translation(tx: float, ty: float, tz: float, batch: int = 1, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(B, 4, 4) pure translation."""
    T = torch.eye(4, dtype=dtype).repeat(batch, 1, 1)
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = tx, ty, tz
    return T


def rotation_y(angle: float, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(1, 4, 4) rotation by ``angle`` about the camera y axis: x' = cos x + sin z, z' = -sin x + cos z."""
    c, s = math.cos(angle), math.sin(angle)
    T = torch.eye(4, dtype=dtype)
    T[0, 0], T[0, 2], T[2, 0], T[2, 2] = c, s, -s, c
    return T.unsqueeze(0)


def test_pixel_grid_values():
    """Channel 0 is the column index, channel 1 the row index, channel 2 ones."""
    grid = pixel_grid(2, 3, dtype=torch.float64)
    assert grid.shape == (1, 3, 2, 3) and grid.dtype == torch.float64
    assert torch.equal(grid[0, 0], torch.tensor([[0.0, 1, 2], [0, 1, 2]], dtype=torch.float64))
    assert torch.equal(grid[0, 1], torch.tensor([[0.0, 0, 0], [1, 1, 1]], dtype=torch.float64))
    assert torch.equal(grid[0, 2], torch.ones(2, 3, dtype=torch.float64))


def test_backproject_hand_values():
    """Pixel (u, v) at depth Z lifts to (Z (u - cx) / fx, Z (v - cy) / fy, Z).

    With fx = 2, fy = 4, cx = 1, cy = 0.5 and Z = 3, pixel (u, v) = (2, 1) gives (1.5, 0.375, 3).
    """
    K = intrinsics(2.0, 4.0, 1.0, 0.5)
    depth = torch.full((1, 1, 2, 3), 3.0)
    points = backproject(depth, torch.linalg.inv(K))
    assert torch.allclose(points[0, :, 1, 2], torch.tensor([1.5, 0.375, 3.0]))
    # The 3x3 form of the inverse gives the same points.
    assert torch.allclose(backproject(depth, torch.linalg.inv(K[:, :3, :3])), points)


def test_backproject_project_round_trip_batch_of_three():
    """project(backproject(depth)) is the pixel grid and z is the depth, for a different K per item."""
    torch.manual_seed(0)
    K = torch.cat([intrinsics(5.0, 6.0, 3.5, 2.0), intrinsics(8.0, 7.0, 3.0, 2.5), intrinsics(4.0, 4.0, 2.0, 1.0)])
    depth = torch.rand(3, 1, 5, 7) * 10 + 0.5
    points = backproject(depth, torch.linalg.inv(K))
    pixels, z = project(points, K)
    assert torch.allclose(pixels, pixel_grid(5, 7).expand(3, -1, -1, -1)[:, :2], atol=1e-4)
    assert torch.allclose(z, depth)


def test_transform_points_hand_values():
    """A rotation by 90 degrees about y maps (1, 2, 3) to (cos x + sin z, y, -sin x + cos z) = (3, 2, -1),
    and a translation then adds (t_x, t_y, t_z)."""
    T = rotation_y(math.pi / 2, dtype=torch.float64)
    T[0, :3, 3] = torch.tensor([10.0, 20.0, 30.0], dtype=torch.float64)
    points = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64).reshape(1, 3, 1)
    moved = transform_points(T, points)
    assert torch.allclose(moved.flatten(), torch.tensor([13.0, 22.0, 29.0], dtype=torch.float64))


@pytest.mark.parametrize("align_corners", [True, False])
def test_integer_pixel_sampling_is_exact(align_corners: bool):
    """grid_sample at pixels_to_grid(integer (u, v)) returns image[v, u] for both normalisations."""
    torch.manual_seed(0)
    image = torch.rand(1, 3, 6, 9, dtype=torch.float64)
    u = torch.randint(0, 9, (1, 4, 5)).to(torch.float64)
    v = torch.randint(0, 6, (1, 4, 5)).to(torch.float64)
    grid = pixels_to_grid(torch.stack([u, v], 1), 6, 9, align_corners)
    sampled = F.grid_sample(image, grid, mode="bilinear", align_corners=align_corners)
    expected = image[0][:, v[0].long(), u[0].long()].unsqueeze(0)
    assert torch.allclose(sampled, expected, atol=1e-12)


def test_pixels_to_grid_formulas():
    """align_corners=True: x_n = 2u / (W - 1) - 1, so u = 0 -> -1 and u = W - 1 -> 1;
    align_corners=False: x_n = (2u + 1) / W - 1, so the image edges u = -0.5 and u = W - 0.5 are -1 and 1."""
    width, height = 5, 3
    pixels = torch.tensor([[0.0, 4.0, -0.5, 4.5], [0.0, 2.0, -0.5, 2.5]]).reshape(1, 2, 1, 4)
    grid_true = pixels_to_grid(pixels, height, width, align_corners=True)[0, 0]
    grid_false = pixels_to_grid(pixels, height, width, align_corners=False)[0, 0]
    assert torch.allclose(grid_true[:2], torch.tensor([[-1.0, -1.0], [1.0, 1.0]]))
    assert torch.allclose(grid_false[2:], torch.tensor([[-1.0, -1.0], [1.0, 1.0]]))
    assert torch.allclose(grid_true[2:], torch.tensor([[-1.25, -1.5], [1.25, 1.5]]))


@pytest.mark.parametrize("align_corners", [True, False])
def test_identity_pose_warps_image_onto_itself(align_corners: bool):
    """With T = I every pixel lands on itself, so the warp returns the source and the mask is all ones."""
    torch.manual_seed(0)
    source = torch.rand(2, 3, 8, 12)
    K = intrinsics(10.0, 10.0, 5.5, 3.5).repeat(2, 1, 1)
    depth = torch.rand(2, 1, 8, 12) * 20 + 1
    warped, valid = warp_image(source, depth, translation(0, 0, 0, batch=2), K, torch.linalg.inv(K), align_corners)
    assert torch.allclose(warped, source, atol=1e-5)
    assert torch.equal(valid, torch.ones(2, 1, 8, 12))


def test_translation_shifts_fronto_parallel_plane_by_f_tx_over_z():
    """A target point (X, Y, Z) moves to (X + tx, Y, Z) in the source, so target pixel u samples source pixel
    u + f tx / Z. With f = 10, tx = 1, Z = 5 that is 2 pixels: warped[..., u] = source[..., u + 2] away from the
    right border (torch.roll by -2), and the last 2 columns fall outside the source (mask 0)."""
    torch.manual_seed(0)
    source = torch.rand(1, 3, 6, 10)
    K = intrinsics(10.0, 10.0, 4.5, 2.5)
    depth = torch.full((1, 1, 6, 10), 5.0)
    warped, valid = warp_image(source, depth, translation(1.0, 0, 0), K, torch.linalg.inv(K))
    assert torch.allclose(warped[..., :-2], torch.roll(source, shifts=-2, dims=-1)[..., :-2], atol=1e-5)
    expected_valid = torch.ones(1, 1, 6, 10)
    expected_valid[..., -2:] = 0
    assert torch.equal(valid, expected_valid)
    # Border padding repeats the last column where the samples fall outside.
    assert torch.allclose(warped[..., -2:], source[..., -1:].expand(-1, -1, -1, 2), atol=1e-5)


def test_subpixel_shift_on_horizontal_ramp_batch_of_three():
    """Bilinear sampling is exact on an image linear in u: I(u) = 0.1 u gives warped(u) = 0.1 (u + f_b tx / Z).

    Three items with focal lengths 6, 9 and 12, tx = 0.5, Z = 4: shifts 0.75, 1.125 and 1.5 pixels (checked
    where u + shift stays inside the 16-pixel-wide image), and the validity mask at the right border."""
    width = 16
    ramp = (0.1 * torch.arange(width, dtype=torch.float64)).expand(3, 3, 5, width).contiguous()
    K = torch.cat([intrinsics(f, f, 7.5, 2.0, dtype=torch.float64) for f in (6.0, 9.0, 12.0)])
    depth = torch.full((3, 1, 5, width), 4.0, dtype=torch.float64)
    T = translation(0.5, 0, 0, batch=3, dtype=torch.float64)
    warped, valid = warp_image(ramp, depth, T, K, torch.linalg.inv(K))
    u = torch.arange(width - 2, dtype=torch.float64)
    # Valid means landing within the image area u <= W - 0.5 = 15.5: with shift 0.75 column 15 (-> 15.75) is
    # out and column 14 (-> 14.75) in; with shift 1.125 column 14 (-> 15.125) is in and column 15 out.
    assert torch.equal(valid[0, 0, 0], torch.tensor([1.0] * 15 + [0.0], dtype=torch.float64))
    assert torch.equal(valid[1, 0, 0], torch.tensor([1.0] * 15 + [0.0], dtype=torch.float64))
    for b, shift in enumerate((0.75, 1.125, 1.5)):
        assert torch.allclose(warped[b, :, :, : width - 2], (0.1 * (u + shift)).expand(3, 5, -1), atol=1e-9)
        # Each item equals the same warp run alone with its own K.
        item = slice(b, b + 1)
        alone, _ = warp_image(ramp[item], depth[item], T[item], K[item], torch.linalg.inv(K[item]))
        assert torch.allclose(alone, warped[b : b + 1], atol=1e-12)


def test_rotation_about_y_moves_principal_point_by_f_tan():
    """Rotating the camera content by angle a about y maps the optical-axis ray (0, 0, 1) to (sin a, 0, cos a),
    which projects to u = cx + f tan a, v = cy, whatever the depth. A pure rotation therefore warps identically
    for any depth map."""
    angle = 0.1
    K = intrinsics(20.0, 20.0, 4.0, 3.0, dtype=torch.float64)
    T = rotation_y(angle, dtype=torch.float64)
    for value in (2.0, 30.0):
        depth = torch.full((1, 1, 7, 9), value, dtype=torch.float64)
        pixels, z = project(transform_points(T, backproject(depth, torch.linalg.inv(K))), K)
        expected = torch.tensor([4.0 + 20.0 * math.tan(angle), 3.0], dtype=torch.float64)
        assert torch.allclose(pixels[0, :, 3, 4], expected)
        assert torch.allclose(z[0, 0, 3, 4], torch.tensor(value * math.cos(angle), dtype=torch.float64))
    torch.manual_seed(0)
    source = torch.rand(1, 3, 7, 9, dtype=torch.float64)
    near, _ = warp_image(source, torch.full((1, 1, 7, 9), 2.0, dtype=torch.float64), T, K, torch.linalg.inv(K))
    far, _ = warp_image(source, torch.full((1, 1, 7, 9), 30.0, dtype=torch.float64), T, K, torch.linalg.inv(K))
    assert torch.allclose(near, far, atol=1e-12)


def test_points_behind_source_camera_are_invalid():
    """Moving the camera 10 m forward past a plane at Z = 5 puts every point at z = -5 < 0: mask all 0."""
    K = intrinsics(10.0, 10.0, 3.5, 2.5)
    depth = torch.full((1, 1, 6, 8), 5.0)
    _, valid = warp_image(torch.rand(1, 3, 6, 8), depth, translation(0, 0, -10.0), K, torch.linalg.inv(K))
    assert torch.equal(valid, torch.zeros(1, 1, 6, 8))


def test_warp_gradcheck_float64():
    """Analytic gradients of the warp w.r.t. source, depth and pose match finite differences.

    The pose (small rotation plus translation) puts samples at non-integer positions inside the image, away
    from the kinks of bilinear interpolation and of border clamping."""
    torch.manual_seed(0)
    source = torch.rand(1, 2, 4, 5, dtype=torch.float64, requires_grad=True)
    depth = (torch.rand(1, 1, 4, 5, dtype=torch.float64) * 2 + 8).requires_grad_()
    T = rotation_y(0.01, dtype=torch.float64)
    T[0, :3, 3] = torch.tensor([0.13, 0.07, 0.05], dtype=torch.float64)
    T.requires_grad_()
    K = intrinsics(4.0, 4.0, 2.0, 1.5, dtype=torch.float64)

    def warp(src: torch.Tensor, d: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
        return warp_image(src, d, pose, K, torch.linalg.inv(K))[0]

    assert torch.autograd.gradcheck(warp, (source, depth, T))


def test_dtype_follows_inputs():
    """float64 inputs give float64 outputs, float32 give float32."""
    for dtype in (torch.float32, torch.float64):
        K = intrinsics(5.0, 5.0, 2.0, 2.0, dtype=dtype)
        source, depth = torch.rand(1, 3, 5, 5, dtype=dtype), torch.ones(1, 1, 5, 5, dtype=dtype)
        warped, valid = warp_image(source, depth, translation(0, 0, 0, dtype=dtype), K, torch.linalg.inv(K))
        assert warped.dtype == dtype and valid.dtype == dtype


def test_bad_shapes_raise_with_names():
    K = intrinsics(5.0, 5.0, 2.0, 2.0)
    with pytest.raises(ValueError, match="depth must have shape"):
        backproject(torch.ones(1, 5, 5), K)
    with pytest.raises(ValueError, match="inv_K must have shape"):
        backproject(torch.ones(1, 1, 5, 5), torch.eye(2).unsqueeze(0))
    with pytest.raises(ValueError, match="inv_K has batch size 1, expected 2"):
        backproject(torch.ones(2, 1, 5, 5), K)
    with pytest.raises(ValueError, match="T must have shape"):
        transform_points(torch.eye(3).unsqueeze(0), torch.ones(1, 3, 4))
    with pytest.raises(ValueError, match="points must have shape"):
        transform_points(torch.eye(4).unsqueeze(0), torch.ones(1, 4, 4))
    with pytest.raises(ValueError, match="project: K"):
        project(torch.ones(1, 3, 2, 2), torch.eye(4))
    with pytest.raises(ValueError, match="at least 2x2"):
        pixels_to_grid(torch.zeros(1, 2, 1, 1), 1, 5, align_corners=True)
    with pytest.raises(ValueError, match="padding_mode"):
        warp_image(torch.ones(1, 3, 5, 5), torch.ones(1, 1, 5, 5), translation(0, 0, 0), K, K, padding_mode="edge")
