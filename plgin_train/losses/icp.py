"""vid2depth's ICP consistency loss (Mahjourian et al. 2018) with a pure PyTorch point-to-point ICP.

``icp`` aligns one cloud to another like the PCL ``IterativeClosestPoint`` that vid2depth's op wraps:
nearest-neighbour correspondences without a distance limit (a SciPy k-d tree on the CPU, as PCL searches
with FLANN; a chunked brute-force search in difference form on a GPU or without SciPy),
a closed-form rigid fit (Kabsch / SVD with the reflection fix, in float64), ``n_iters`` = 10 iterations (PCL's
default maximum), and residuals from the correspondences of the last iteration with the final transform
(PCL's ``correspondences_``). No compiled op is needed (vid2depth's PCL op is notoriously hard to build).

``ICPLoss`` follows vid2depth's ``model.py``: every frame has a depth, and for every **ordered** pair of
adjacent frames (source i, target j), i.e. both directions of each neighbour pair (4 pairs for frames
(-1, 0, 1)), the target cloud ``Q_j`` (every pixel of ``("depth", j, s)`` back-projected) is moved by the
ego-motion ``("T", j, i)`` and aligned by ICP to the source cloud ``Q_i``; ICP returns the correction ``T'``
as vid2depth's 6-vector ``(tx, ty, tz, rx, ry, rz)`` and the residuals ``r = q_c(p) - T'(p)``. The loss is
``weight * sum_s (1/2^s) sum_pairs (mean|T'| + mean|r|)``, so every frame's depth gets a gradient.

Gradient rule, as vid2depth's ``icp_grad.py`` (the ICP op is not differentiated):

* Residual term: the gradient of ``r`` goes to the **un-moved** target cloud ``Q_j`` with an identity
  Jacobian, ``dL/dQ_j = -dL/dr`` (neither the ego-motion's rotation nor ``T'`` enters it); the ego-motion and
  the source cloud receive nothing from this term.
* Transform term: the gradient of ``T'`` goes to the ego-motion's 6-vector with an identity Jacobian,
  ``dL/d(ego) = -dL/dT'``. Here the ego-motion is a matrix, so its 6-vector is recovered as
  ``(t, rx, ry, rz)`` with ``R = Rx Ry Rz`` (``matrix_to_euler``), which inverts PoseExpNet's pose vector
  exactly: the network's outputs receive ``-sign(T') / (6 B)``. The depths receive nothing from this term.

Remaining differences from vid2depth:

* Poses: vid2depth's network predicts the motion between consecutive frames and negates the 6-vector for
  the opposite direction; here the pose network's ``("T", 0, f)`` is used as it is and ``("T", f, 0)`` is its
  exact inverse (``model.reverse_pose: invert``). The two agree to first order in the motion; the transform
  term's gradient reaches the inverted poses through the inversion (``-R^T`` on the translation instead of
  ``-I``). Pairs between two non-zero frames (5-frame samples) compose ``("T", 0, i) ("T", j, 0)``.
* The correction's angles are read from ``T'`` with vid2depth's own decomposition (``rx = atan2(R21, R22)``,
  ``ry = atan2(-R20, hypot(R21, R22))``, ``rz = atan2(R10, R00)``), as in its kernel; PCL may also stop
  before 10 iterations on its convergence tests, which are not reproduced.
* Density: vid2depth uses every pixel of every scale (53,248 points at 128 x 416), the default here
  (``n_c = n_r = 1``). ``n_c``, ``n_r`` > 1 subsample both clouds on the WCL's sparse grid (random offsets
  redrawn at every call, the same grid for both clouds) for cheaper runs, which changes the result
  (measured in FIDELITY.md, ``scripts/icp_density.py``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

try:  # optional: an exact k-d tree search on the CPU (the brute-force search is quadratic)
    from scipy.spatial import cKDTree
except ImportError:  # pragma: no cover - depends on the environment
    cKDTree = None

from plgin_train.geometry.camera import backproject
from plgin_train.geometry.pose import matrix_to_euler
from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import (
    check_frame_ids,
    check_grid,
    draw_grid_offsets,
    fetch,
    fetch_intrinsics,
    full_precision,
    sample_grid,
)
from plgin_train.ot import squared_distances
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS

#: Upper bound on the (B, chunk, M) distance block held at once by the nearest-neighbour search.
_NN_BLOCK_ELEMENTS = 1 << 22


def _check_cloud(cloud: Tensor, name: str) -> None:
    if cloud.dim() != 3 or cloud.shape[2] != 3:
        raise ValueError(f"icp: {name} must have shape (B, N, 3), got {tuple(cloud.shape)}")


def nearest_neighbours(points: Tensor, reference: Tensor) -> tuple[Tensor, Tensor]:
    """Index and squared distance of each point's nearest reference point (exact, no gradient).

    On the CPU with SciPy installed a k-d tree per batch item (``scipy.spatial.cKDTree``, like PCL's FLANN
    search; O(N log M)); otherwise, e.g. on a GPU, a chunked brute-force search in difference form (O(N M)).
    Both are exact, so they agree except on exact ties.

    Args:
        points: (B, N, 3) query points.
        reference: (B, M, 3) candidate points.

    Returns:
        indices: (B, N) int64 indices into ``reference``.
        squared_distance: (B, N) squared distances to those neighbours, in the points' dtype.
    """
    if points.device.type == "cpu" and cKDTree is not None:
        return _nearest_neighbours_kdtree(points, reference)
    return _nearest_neighbours_brute_force(points, reference)


def _nearest_neighbours_kdtree(points: Tensor, reference: Tensor) -> tuple[Tensor, Tensor]:
    query = points.detach().double().numpy()
    candidates = reference.detach().double().numpy()
    indices, distances = [], []
    for b in range(points.shape[0]):
        distance, index = cKDTree(candidates[b]).query(query[b], k=1)
        indices.append(torch.from_numpy(np.asarray(index, dtype=np.int64)))
        distances.append(torch.from_numpy(np.asarray(distance)) ** 2)
    return torch.stack(indices), torch.stack(distances).to(points.dtype)


def _nearest_neighbours_brute_force(points: Tensor, reference: Tensor) -> tuple[Tensor, Tensor]:
    batch, count, _ = points.shape
    chunk = max(1, _NN_BLOCK_ELEMENTS // max(1, batch * reference.shape[1]))
    indices, distances = [], []
    with torch.no_grad():
        for start in range(0, count, chunk):
            block = squared_distances(points[:, start : start + chunk], reference)
            distance, index = block.min(dim=2)
            indices.append(index)
            distances.append(distance)
    return torch.cat(indices, dim=1), torch.cat(distances, dim=1)


def rigid_fit(source: Tensor, target: Tensor, weights: Tensor) -> tuple[Tensor, Tensor]:
    """Weighted least-squares rigid transform mapping ``source`` onto ``target`` (Kabsch), in float64.

    Minimises ``sum_i w_i |R p_i + t - q_i|^2``: with centroids ``p_bar``, ``q_bar`` and
    ``H = sum_i w_i (p_i - p_bar)(q_i - q_bar)^T = U S V^T``, ``R = V diag(1, 1, det(V U^T)) U^T`` (the sign
    excludes reflections) and ``t = q_bar - R p_bar``.

    Args:
        source: (B, N, 3) points p.
        target: (B, N, 3) corresponding points q.
        weights: (B, N) non-negative weights (0 drops a pair).

    Returns:
        transform: (B, 4, 4) float64 transform.
        valid: (B,) bool, False where fewer than 3 pairs have weight (the fit is then undetermined).
    """
    p, q, w = source.double(), target.double(), weights.double()
    total = w.sum(dim=1, keepdim=True)
    valid = (w > 0).sum(dim=1) >= 3
    w_norm = (w / total.clamp_min(1e-12)).unsqueeze(2)
    p_bar = (w_norm * p).sum(dim=1, keepdim=True)
    q_bar = (w_norm * q).sum(dim=1, keepdim=True)
    H = ((p - p_bar) * w_norm).transpose(1, 2) @ (q - q_bar)
    U, _, Vh = torch.linalg.svd(H)
    V = Vh.transpose(1, 2)
    sign = torch.sign(torch.linalg.det(V @ U.transpose(1, 2)))
    correction = torch.diag_embed(torch.stack([torch.ones_like(sign), torch.ones_like(sign), sign], dim=1))
    R = V @ correction @ U.transpose(1, 2)
    t = q_bar.transpose(1, 2) - R @ p_bar.transpose(1, 2)
    transform = torch.eye(4, dtype=torch.float64, device=source.device).repeat(source.shape[0], 1, 1)
    transform[:, :3, :3] = R
    transform[:, :3, 3:] = t
    return transform, valid


def _apply(transform: Tensor, cloud: Tensor) -> Tensor:
    """(B, N, 3) cloud mapped by a (B, 4, 4) transform."""
    return cloud @ transform[:, :3, :3].transpose(1, 2) + transform[:, :3, 3].unsqueeze(1)


def icp(source: Tensor, target: Tensor, n_iters: int = 10, max_distance: float | None = None) -> tuple[Tensor, Tensor]:
    """Point-to-point ICP: the rigid correction that moves ``source`` onto ``target``, and the residuals.

    Each iteration matches every transformed source point to its nearest target point and refits the rigid
    transform from the original source to the matches. As in PCL, the residuals use the matches of the last
    iteration (found before its fit) with the final transform; with ``n_iters = 0`` the transform is the
    identity and the matches are the plain nearest neighbours. Nothing here carries a gradient (the callers
    choose the gradient rule).

    Args:
        source: (B, N, 3) cloud to move (vid2depth: the target-frame cloud moved by the ego-motion).
        target: (B, M, 3) fixed cloud (vid2depth: the source-frame cloud).
        n_iters: number of match-and-fit iterations.
        max_distance: pairs farther apart are unmatched: excluded from the fit, residual zero. None (vid2depth)
            matches every point.

    Returns:
        transform: (B, 4, 4) correction ``T'`` in the source's dtype, ``T'(p) ~ q`` (identity where a fit had
            fewer than 3 matches).
        residual: (B, N, 3) ``r = q_c(p) - T'(p)`` per source point, zero where unmatched.
    """
    _check_cloud(source, "source")
    _check_cloud(target, "target")
    if source.shape[0] != target.shape[0]:
        raise ValueError(f"icp: source and target batch sizes differ: {source.shape[0]} and {target.shape[0]}")
    if n_iters < 0:
        raise ValueError(f"icp: n_iters must be >= 0, got {n_iters}")
    if max_distance is not None and not max_distance > 0:
        raise ValueError(f"icp: max_distance must be positive or None, got {max_distance}")
    source, target = source.detach(), target.detach()

    def match(transform: Tensor) -> tuple[Tensor, Tensor]:
        index, distance = nearest_neighbours(_apply(transform, source), target)
        matched = torch.gather(target, 1, index.unsqueeze(2).expand(-1, -1, 3))
        if max_distance is None:
            return matched, torch.ones_like(distance)
        return matched, (distance <= max_distance**2).to(distance.dtype)

    with torch.no_grad():
        transform = torch.eye(4, dtype=source.dtype, device=source.device).repeat(source.shape[0], 1, 1)
        matched, weight = match(transform)
        for iteration in range(n_iters):
            if iteration > 0:
                matched, weight = match(transform)
            fitted, valid = rigid_fit(source, matched, weight)
            transform = torch.where(valid[:, None, None], fitted.to(source.dtype), transform)
        residual = (matched - _apply(transform, source)) * weight.unsqueeze(2)
    return transform, residual


def vid2depth_transform_vector(transform: Tensor) -> Tensor:
    """(B, 6) ``(tx, ty, tz, rx, ry, rz)`` of a (B, 4, 4) rigid transform, decomposed as vid2depth's kernel does.

    ``rx = atan2(R21, R22)``, ``ry = atan2(-R20, hypot(R21, R22))``, ``rz = atan2(R10, R00)`` (the angles of
    ``R = Rz Ry Rx``); zero for the identity, and equal to the rotation vector to first order.
    """
    R = transform[:, :3, :3]
    rx = torch.atan2(R[:, 2, 1], R[:, 2, 2])
    ry = torch.atan2(-R[:, 2, 0], torch.hypot(R[:, 2, 1], R[:, 2, 2]))
    rz = torch.atan2(R[:, 1, 0], R[:, 0, 0])
    return torch.cat([transform[:, :3, 3], torch.stack([rx, ry, rz], dim=1)], dim=1)


def ego_motion_vector(transform: Tensor) -> Tensor:
    """(B, 6) ``(tx, ty, tz, rx, ry, rz)`` with ``R = Rx Ry Rz``: PoseExpNet's pose vector of the transform.

    Differentiable; the exact inverse of ``euler_pose_vec_to_transform`` away from gimbal lock, so a
    gradient on it is a gradient on the pose network's 6 outputs.
    """
    return torch.cat([transform[:, :3, 3], matrix_to_euler(transform[:, :3, :3])], dim=1)


def icp_consistency(
    target_cloud: Tensor, source_cloud: Tensor, ego_motion: Tensor, n_iters: int = 10
) -> tuple[Tensor, Tensor]:
    """vid2depth's two ICP terms for one pair, with its gradient rule (see the module docstring).

    Args:
        target_cloud: (B, N, 3) un-moved cloud of the target frame (receives the residual term's gradient).
        source_cloud: (B, M, 3) source-frame cloud (receives no gradient).
        ego_motion: (B, 4, 4) transform mapping target-camera points into the source camera (receives the
            transform term's gradient, on its 6-vector ``ego_motion_vector``).
        n_iters: ICP iterations.

    Returns:
        transform_term: scalar ``mean|T'|`` over batch and the 6 components.
        residual_term: scalar ``mean|r|`` over batch, points and coordinates.
    """
    moved = _apply(ego_motion.detach(), target_cloud.detach())
    correction, residual = icp(moved, source_cloud, n_iters)
    xi = vid2depth_transform_vector(correction)
    # Straight-through terms: the values are those of T' and r; the derivatives are -I on the ego-motion's
    # 6-vector and on the un-moved target points respectively (vid2depth's icp_grad.py).
    ego = ego_motion_vector(ego_motion)
    transform_term = (xi - (ego - ego.detach())).abs().mean()
    residual_term = (residual - (target_cloud - target_cloud.detach())).abs().mean()
    return transform_term, residual_term


def adjacent_pairs(frame_ids: Sequence[int]) -> list[tuple[int, int]]:
    """``(target, source)`` for both directions of every pair of neighbouring frame ids, in temporal order.

    ``(0, -1, 1)`` gives ``[(-1, 0), (0, -1), (0, 1), (1, 0)]``.
    """
    ordered = sorted(frame_ids)
    pairs = []
    for earlier, later in zip(ordered, ordered[1:]):
        pairs += [(earlier, later), (later, earlier)]
    return pairs


@LOSSES.register("icp")
class ICPLoss(Loss):
    """``weight * sum_s (1/2^s) sum_{(j, i)} (mean|T'| + mean|r|)`` over the ordered adjacent pairs.

    Target ``j`` and source ``i`` run over ``adjacent_pairs(frame_ids)``; the pair's ego-motion is
    ``("T", j, i)``, taken from the outputs or composed as ``("T", 0, i) @ ("T", j, 0)``.

    Args:
        weight: icp_weight (vid2depth: 0.1).
        n_iters: ICP iterations per pair (PCL's default maximum, 10).
        n_c: vertical grid interval in rows for subsampling both clouds (1: every pixel, like vid2depth).
        n_r: horizontal grid interval in columns (1: every pixel).
        frame_ids: frame ids of the batch; they must contain 0 and at least one other frame.
        scales: depth scales ``s`` to evaluate, each with ``("inv_K", s)`` (vid2depth: all four).
    """

    needs = frozenset({DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS})

    def __init__(
        self,
        *,
        weight: float = 0.1,
        n_iters: int = 10,
        n_c: int = 1,
        n_r: int = 1,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        if n_iters < 0:
            raise ValueError(f"icp: n_iters must be >= 0, got {n_iters}")
        check_grid(n_c, n_r, "icp")
        self.scales = tuple(scales)
        if not self.scales or any(s < 0 for s in self.scales):
            raise ValueError(f"icp: scales must be a non-empty list of scales >= 0, got {list(self.scales)}")
        check_frame_ids(frame_ids, "icp")
        self.pairs = adjacent_pairs(frame_ids)
        self.weight = weight
        self.n_iters = n_iters
        self.n_c = n_c
        self.n_r = n_r

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"icp": weighted loss}``; reads ``("depth", f, s)``, ``("T", a, b)`` and ``("inv_K", s)``."""
        total = None
        for s in self.scales:
            inv_K = full_precision(fetch_intrinsics(batch, outputs, s, "icp")[1])
            with torch.autocast(device_type=inv_K.device.type, enabled=False):
                term = self._scale_loss(outputs, inv_K, s) / 2**s
            total = term if total is None else total + term
        return {"icp": self.weight * total}

    def _pose(self, outputs: dict, target: int, source: int) -> Tensor:
        """``("T", target, source)``, composed through frame 0 when the model does not output it."""
        if ("T", target, source) in outputs or 0 in (target, source):
            return full_precision(fetch(outputs, ("T", target, source), "outputs", "icp"))
        to_zero = full_precision(fetch(outputs, ("T", target, 0), "outputs", "icp"))
        from_zero = full_precision(fetch(outputs, ("T", 0, source), "outputs", "icp"))
        return from_zero @ to_zero

    def _scale_loss(self, outputs: dict, inv_K: Tensor, s: int) -> Tensor:
        """Scalar ``sum_pairs (mean|T'| + mean|r|)`` at scale ``s``."""
        frames = sorted({f for pair in self.pairs for f in pair})
        depths = {f: full_precision(fetch(outputs, ("depth", f, s), "outputs", "icp")) for f in frames}
        height, width = depths[0].shape[-2:]
        m_c, m_r = draw_grid_offsets(self.n_c, self.n_r, height, width)
        clouds = {
            f: sample_grid(backproject(depth, inv_K), self.n_c, self.n_r, m_c, m_r).transpose(1, 2)
            for f, depth in depths.items()
        }
        total = None
        for target, source in self.pairs:
            ego_motion = self._pose(outputs, target, source)
            transform_term, residual_term = icp_consistency(clouds[target], clouds[source], ego_motion, self.n_iters)
            pair = transform_term + residual_term
            total = pair if total is None else total + pair
        return total
