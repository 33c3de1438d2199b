"""Vectorised ray casting of the synthetic street: camera views (colour and depth) and Velodyne scans."""

from __future__ import annotations

import numpy as np

from plgin_train.data.synthetic.scene import (
    SKY_DEPTH,
    VELO_MAX_RANGE,
    Scene,
    box_albedo,
    ground_albedo,
    shade,
    sky_color,
)

_BOX_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]])
_CORNER_SELECT = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=bool)


def _box_pixel_bounds(
    lo: np.ndarray, hi: np.ndarray, cam_T_world: np.ndarray, K: np.ndarray, near: float = 0.05
) -> tuple[float, float, float, float] | None:
    """Pixel bounding rectangle (u0, u1, v0, v1) of a box's part in front of the camera, None if behind.

    The box is clipped by the plane z_cam = near: the corners in front plus the points where the 12 edges
    cross the plane bound its visible part, and the projection of a convex body is the hull of its vertices.
    """
    corners = np.where(_CORNER_SELECT, hi, lo)
    cam = corners @ cam_T_world[:3, :3].T + cam_T_world[:3, 3]
    depth = cam[:, 2]
    points = [cam[depth >= near]]
    a, b = cam[_BOX_EDGES[:, 0]], cam[_BOX_EDGES[:, 1]]
    crossing = (a[:, 2] - near) * (b[:, 2] - near) < 0
    if crossing.any():
        a, b = a[crossing], b[crossing]
        alpha = (near - a[:, 2]) / (b[:, 2] - a[:, 2])
        points.append(a + alpha[:, None] * (b - a))
    visible = np.concatenate(points)
    if len(visible) == 0:
        return None
    u = K[0, 0] * visible[:, 0] / visible[:, 2] + K[0, 2]
    v = K[1, 1] * visible[:, 1] / visible[:, 2] + K[1, 2]
    return float(u.min()), float(u.max()), float(v.min()), float(v.max())


def _cast(
    scene: Scene,
    origin: np.ndarray,
    directions: np.ndarray,
    boxes: list[tuple[int, slice, slice]],
    ground: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest intersection of rays ``origin + t d`` (t > 0) with the ground plane and boxes.

    Args:
        origin: (3,) common ray origin (world).
        directions: (3, H, W) ray directions (world, not necessarily unit).
        boxes: ``(box index, row slice, column slice)``: the rays each box may hit (screen-space culling).

    Returns:
        t (H, W), inf where nothing is hit; box index (H, W), -1 for the ground and -2 for nothing;
        axis (H, W) of the face normal (2 for the ground).
    """
    shape = directions.shape[1:]
    t_best = np.full(shape, np.inf)
    hit_box = np.full(shape, -2, dtype=np.int64)
    hit_axis = np.full(shape, 2, dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        if ground:
            t_ground = -origin[2] / directions[2]
            on_ground = (directions[2] < 0) & (t_ground > 0)
            t_best[on_ground] = t_ground[on_ground]
            hit_box[on_ground] = -1
        inverse = 1.0 / directions
        for index, rows, cols in boxes:
            lo, hi = scene.box_min[index], scene.box_max[index]
            t_enter = []
            t_exit = None
            for axis in range(3):
                inv = inverse[axis, rows, cols]
                t1 = (lo[axis] - origin[axis]) * inv
                t2 = (hi[axis] - origin[axis]) * inv
                near = np.minimum(t1, t2)
                far = np.maximum(t1, t2)
                t_enter.append(near)
                t_exit = far if t_exit is None else np.minimum(t_exit, far)
            entry = np.maximum(np.maximum(t_enter[0], t_enter[1]), t_enter[2])
            current = t_best[rows, cols]
            hit = (entry <= t_exit) & (entry > 1e-6) & (entry < current)
            if not hit.any():
                continue
            axis_of_entry = np.where(
                (t_enter[0] >= t_enter[1]) & (t_enter[0] >= t_enter[2]), 0, np.where(t_enter[1] >= t_enter[2], 1, 2)
            )
            t_best[rows, cols] = np.where(hit, entry, current)
            hit_box[rows, cols] = np.where(hit, index, hit_box[rows, cols])
            hit_axis[rows, cols] = np.where(hit, axis_of_entry, hit_axis[rows, cols])
    return t_best, hit_box, hit_axis


def _surface_color(
    scene: Scene, points: np.ndarray, directions: np.ndarray, box: np.ndarray, axis: np.ndarray, footprint: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Shaded colour and albedo (N, 3) of hit points (N, 3) seen along ``directions`` (N, 3)."""
    albedo = np.empty_like(points)
    normals = np.zeros_like(points)
    rows = np.arange(len(points))
    normals[rows, axis] = -np.sign(directions[rows, axis])
    on_ground = box == -1
    albedo[on_ground] = ground_albedo(
        points[on_ground, 0], points[on_ground, 1], footprint[on_ground], scene.ground_offset
    )
    on_box = ~on_ground
    albedo[on_box] = box_albedo(scene, box[on_box], axis[on_box], points[on_box], footprint[on_box])
    albedo = np.clip(albedo, 0.0, 1.0)
    return albedo * shade(scene, normals, points[:, 2])[:, None], albedo


def _camera_boxes(
    scene: Scene, world_T_cam: np.ndarray, K: np.ndarray, u: np.ndarray, v: np.ndarray
) -> list[tuple[int, slice, slice]]:
    """Screen-space culling: for each box in view, the rows/columns of the ray grid (coords u, v) it covers."""
    out = []
    cam_T_world = np.linalg.inv(world_T_cam)
    for index in range(len(scene.kind)):
        bounds = _box_pixel_bounds(scene.box_min[index], scene.box_max[index], cam_T_world, K)
        if bounds is None:
            continue
        u0, u1, v0, v1 = bounds
        c0, c1 = np.searchsorted(u, u0 - 1.0), np.searchsorted(u, u1 + 1.0, side="right")
        r0, r1 = np.searchsorted(v, v0 - 1.0), np.searchsorted(v, v1 + 1.0, side="right")
        if c0 < c1 and r0 < r1:
            out.append((index, slice(r0, r1), slice(c0, c1)))
    return out


def _pixel_rays(world_T_cam: np.ndarray, K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(3, len(v), len(u)) world directions of pixel coordinates u (columns) and v (rows), camera z = 1."""
    x = ((u - K[0, 2]) / K[0, 0])[None, :]
    y = ((v - K[1, 2]) / K[1, 1])[:, None]
    r = world_T_cam[:3, :3]
    return np.stack([r[i, 0] * x + r[i, 1] * y + r[i, 2] for i in range(3)])


def render_view(
    scene: Scene,
    world_T_cam: np.ndarray,
    K: np.ndarray,
    height: int,
    width: int,
    supersample: int = 2,
    gain: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Render a pinhole camera (x right, y down, z forward; pixel centres at integer coordinates).

    Args:
        scene: the street (at the frame to render: :meth:`Scene.at_frame`).
        world_T_cam: (4, 4) camera -> world.
        K: (3, 3) intrinsics.
        height, width: image size.
        supersample: colour samples per pixel along each axis, averaged (box filter).
        gain: exposure factor applied to the colour before quantisation (clipped at white).

    Returns:
        rgb (height, width, 3) uint8 and depth (height, width) float32: camera z at the pixel centre,
        ``SKY_DEPTH`` (0) where the ray escapes to the sky.
    """
    rgb, depth, _ = render_view_hits(scene, world_T_cam, K, height, width, supersample, gain)
    return rgb, depth


def render_view_hits(
    scene: Scene,
    world_T_cam: np.ndarray,
    K: np.ndarray,
    height: int,
    width: int,
    supersample: int = 2,
    gain: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`render_view` plus the (height, width) int64 index of the box that each pixel centre's ray hits
    first (the ray of the depth map): -1 for the ground, -2 for the sky."""
    origin = world_T_cam[:3, 3]
    # depth: one ray through each pixel centre
    u, v = np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64)
    rays = _pixel_rays(world_T_cam, K, u, v)
    t, centre_box, _ = _cast(scene, origin, rays, _camera_boxes(scene, world_T_cam, K, u, v))
    depth = np.where(np.isfinite(t), t, SKY_DEPTH).astype(np.float32)
    # colour: supersample x supersample rays per pixel, sub-pixel offsets symmetric about the centre
    u = (np.arange(width * supersample) + 0.5) / supersample - 0.5
    v = (np.arange(height * supersample) + 0.5) / supersample - 0.5
    rays = _pixel_rays(world_T_cam, K, u, v)
    t, box, axis = _cast(scene, origin, rays, _camera_boxes(scene, world_T_cam, K, u, v))
    directions = rays.reshape(3, -1).T
    t, box, axis = t.reshape(-1), box.reshape(-1), axis.reshape(-1)
    color = np.empty_like(directions)
    hit = box > -2
    sample_angle = 1.0 / (supersample * np.sqrt(K[0, 0] * K[1, 1]))
    dir_hit = directions[hit]
    norm = np.linalg.norm(dir_hit, axis=1)
    cosine = np.abs(dir_hit[np.arange(len(dir_hit)), axis[hit]]) / norm
    footprint = t[hit] * norm * sample_angle / np.maximum(cosine, 0.05)
    points = origin + t[hit, None] * dir_hit
    color[hit], _ = _surface_color(scene, points, dir_hit, box[hit], axis[hit], footprint)
    color[~hit] = sky_color(directions[~hit])
    color = color.reshape(height, supersample, width, supersample, 3).mean(axis=(1, 3))
    if gain != 1.0:
        color = color * gain
    rgb = np.round(np.clip(color, 0.0, 1.0) * 255.0).astype(np.uint8)
    return rgb, depth, centre_box


def _velodyne_boxes(scene: Scene, world_T_velo: np.ndarray, n_columns: int) -> list[tuple[int, slice, slice]]:
    """Azimuth culling: for each box within range, the scan columns (azimuth 0..360 deg) it may cover.

    The azimuth interval of a box's footprint seen from outside it is spanned by its four corners; 2 deg
    of margin absorb the tilt of the scanner (pitch and roll shift a beam's azimuth by < 0.2 deg).
    """
    origin = world_T_velo[:3, 3]
    heading = np.arctan2(world_T_velo[1, 0], world_T_velo[0, 0])
    gap = np.maximum(np.maximum(scene.box_min[:, :2] - origin[:2], origin[:2] - scene.box_max[:, :2]), 0.0)
    distance = np.hypot(gap[:, 0], gap[:, 1])
    step = 2.0 * np.pi / n_columns
    margin = np.deg2rad(2.0)
    everything = slice(None)
    out = []
    for index in np.flatnonzero(distance < VELO_MAX_RANGE):
        if distance[index] == 0.0:  # the scanner stands over this box's footprint (under a lamp arm)
            out.append((int(index), everything, everything))
            continue
        lo, hi = scene.box_min[index], scene.box_max[index]
        corners_x = np.array([lo[0], hi[0], lo[0], hi[0]]) - origin[0]
        corners_y = np.array([lo[1], lo[1], hi[1], hi[1]]) - origin[1]
        centre = np.arctan2(corners_y.mean(), corners_x.mean())
        delta = np.angle(np.exp(1j * (np.arctan2(corners_y, corners_x) - centre)))
        start = centre - heading + delta.min() - margin
        c0 = int(np.floor(start / step))
        c1 = int(np.ceil((centre - heading + delta.max() + margin) / step)) + 1
        c0, c1 = c0 % n_columns, c0 % n_columns + (c1 - c0)
        if c1 - c0 >= n_columns:
            out.append((int(index), everything, everything))
        elif c1 <= n_columns:
            out.append((int(index), everything, slice(c0, c1)))
        else:
            out.append((int(index), everything, slice(c0, n_columns)))
            out.append((int(index), everything, slice(0, c1 - n_columns)))
    return out


def scan_velodyne(scene: Scene, world_T_velo: np.ndarray) -> np.ndarray:
    """Simulated 64-beam scan from the Velodyne origin: (N, 4) float32 x, y, z (Velodyne frame), reflectance.

    Beams at elevations from +2 to -24.8 deg, azimuth steps of 0.4 deg over 360 deg, returns within
    ``VELO_MAX_RANGE``; reflectance is the surface albedo (mean over RGB).
    """
    elevation = np.deg2rad(np.linspace(2.0, -24.8, 64))[:, None]
    azimuth = np.deg2rad(np.arange(0.0, 360.0, 0.4))[None, :]
    up = np.broadcast_to(np.sin(elevation), (elevation.shape[0], azimuth.shape[1]))
    local = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), up])
    rot = world_T_velo[:3, :3]
    world = np.einsum("ij,jhw->ihw", rot, local)
    origin = world_T_velo[:3, 3]
    t, box, axis = _cast(scene, origin, world, _velodyne_boxes(scene, world_T_velo, azimuth.shape[1]))
    keep = (box > -2) & (t <= VELO_MAX_RANGE)
    directions = world.reshape(3, -1).T[keep.reshape(-1)]
    t_keep, box_keep, axis_keep = t[keep], box[keep], axis[keep]
    points_world = origin + t_keep[:, None] * directions
    footprint = t_keep * np.deg2rad(0.4)
    _, albedo = _surface_color(scene, points_world, directions, box_keep, axis_keep, footprint)
    points_velo = t_keep[:, None] * local.reshape(3, -1).T[keep.reshape(-1)]
    return np.concatenate([points_velo, albedo.mean(axis=1, keepdims=True)], axis=1).astype(np.float32)
