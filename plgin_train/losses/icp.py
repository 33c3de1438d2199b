"""vid2depth's ICP consistency loss (Mahjourian et al. 2018) with a pure PyTorch point-to-point ICP.

``icp`` aligns one cloud to another: nearest-neighbour correspondences (difference-form distances, chunked),
a closed-form weighted rigid fit (Kabsch / SVD with the reflection fix, in float64), repeated ``n_iters``
times. No compiled op is needed (vid2depth's PCL op is notoriously hard to build).

``ICPLoss`` follows REFERENCE.md section 3 with the framework's frames: the target frame 0 and each source
frame f form an adjacent pair, used in one direction as in vid2depth (so only ``("T", 0, f)`` is needed).
The target cloud ``Q_0`` is moved into frame f by the predicted ego-motion ``("T", 0, f)`` and aligned by ICP
to the source cloud ``Q_f``; ICP returns the correction ``T'`` and the
residuals ``r = q_c(p) - T'(p)``. The loss is ``weight * sum_s (1/2^s) sum_f (mean|T'| + mean|r|)``, where
``|T'|`` is the 6-vector (axis-angle, translation) of the correction (zero = identity).

Gradient rule (vid2depth): the correspondences and the ICP solve are constants (computed under ``no_grad``).

* Residual term: ``r = q_c - T'(p)`` with ``T'`` and the matched source points ``q_c`` constant and the moved
  target points ``p = T_{0->f} Q_0`` differentiable, so the gradient ``-dL/dr`` reaches ``p`` and, through it,
  the depth of frame 0 and the ego-motion. The source cloud ``Q_f`` receives nothing.
* Transform term: the correction measures how far the ego-motion is from the one ICP prefers. If the
  ego-motion is perturbed on the left, ``T_{0->f} <- exp(d) T_{0->f}``, the correction becomes
  ``T' exp(-d)``, i.e. its 6-vector changes by ``-d`` to first order in ``d`` and ``T'``. The term is
  evaluated as ``mean|xi' - d(T_{0->f})|``, where ``d(T)`` is the left-perturbation 6-vector of the
  ego-motion, ``vee(T T_detached^-1)`` (skew part of the rotation block, translation column), whose value is
  exactly zero and whose derivative is that of the perturbation. The value is ``mean|xi'|`` and the gradient
  ``-sign(xi') / (6 B)`` reaches only the ego-motion (straight-through), not the depths.

The clouds are subsampled on the sparse grid of the WCL (every ``n_c``-th row and ``n_r``-th column, random
offsets redrawn at every call, the same grid for both clouds) so that the ``N x N`` nearest-neighbour search
stays tractable: 32 x 104 = 3,328 points per cloud at 128 x 416 with the default (4, 4). ``n_c = n_r = 1``
uses every pixel, like vid2depth.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from plgin_train.geometry.camera import backproject, transform_points
from plgin_train.geometry.pose import invert_transform, matrix_to_axis_angle
from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_frame_ids, check_grid, draw_grid_offsets, fetch, full_precision, sample_grid
from plgin_train.losses.wasserstein import squared_distances
from plgin_train.schema import DEPTH_ALL_FRAMES

#: Upper bound on the (B, chunk, M) distance block held at once by the nearest-neighbour search.
_NN_BLOCK_ELEMENTS = 1 << 22


def _check_cloud(cloud: Tensor, name: str) -> None:
    if cloud.dim() != 3 or cloud.shape[2] != 3:
        raise ValueError(f"icp: {name} must have shape (B, N, 3), got {tuple(cloud.shape)}")


def nearest_neighbours(points: Tensor, reference: Tensor) -> tuple[Tensor, Tensor]:
    """Index and squared distance of each point's nearest reference point (no gradient).

    Args:
        points: (B, N, 3) query points.
        reference: (B, M, 3) candidate points.

    Returns:
        indices: (B, N) int64 indices into ``reference``.
        squared_distance: (B, N) squared distances to those neighbours.
    """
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
    transform from the original source to the matches. After the last fit the matches are recomputed for the
    final transform. The transform and the matches carry no gradient; the residual is computed with autograd
    from them, so its gradient reaches ``source`` (and ``target``, through the matched points, unless the
    caller detaches it).

    Args:
        source: (B, N, 3) cloud to move (vid2depth: the target-frame cloud moved by the ego-motion).
        target: (B, M, 3) fixed cloud (vid2depth: the source-frame cloud).
        n_iters: number of match-and-fit iterations (0: identity transform, plain nearest-neighbour residuals).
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

    def match(transform: Tensor) -> tuple[Tensor, Tensor]:
        index, distance = nearest_neighbours(_apply(transform, source.detach()), target.detach())
        if max_distance is None:
            return index, torch.ones_like(distance)
        return index, (distance <= max_distance**2).to(distance.dtype)

    with torch.no_grad():
        transform = torch.eye(4, dtype=source.dtype, device=source.device).repeat(source.shape[0], 1, 1)
        for _ in range(n_iters):
            index, weight = match(transform)
            matched = torch.gather(target.detach(), 1, index.unsqueeze(2).expand(-1, -1, 3))
            fitted, valid = rigid_fit(source.detach(), matched, weight)
            transform = torch.where(valid[:, None, None], fitted.to(source.dtype), transform)
        index, weight = match(transform)
    matched = torch.gather(target, 1, index.unsqueeze(2).expand(-1, -1, 3))
    residual = (matched - _apply(transform, source)) * weight.unsqueeze(2)
    return transform, residual


def transform_to_vector(transform: Tensor) -> Tensor:
    """(B, 6) vector ``(axis-angle, translation)`` of a (B, 4, 4) rigid transform; zero for the identity."""
    return torch.cat([matrix_to_axis_angle(transform[:, :3, :3]), transform[:, :3, 3]], dim=1)


def left_perturbation(transform: Tensor) -> Tensor:
    """Zero-valued (B, 6) vector whose derivative is the left-perturbation coordinates of ``transform``.

    ``D = T T_detached^-1`` equals the identity; for ``T = exp(d) T_0`` its rotation block is
    ``I + [d_w]_x`` and its translation ``d_t`` to first order, so ``(vee(skew(D_R)), D_t)`` has derivative
    ``d``. Its value (zero up to rounding) is subtracted so that the result is exactly zero.

    Args:
        transform: (B, 4, 4) differentiable rigid transform.

    Returns:
        (B, 6) zeros carrying the gradient path ``(d_w, d_t)``.
    """
    delta = transform @ invert_transform(transform.detach())
    R = delta[:, :3, :3]
    rotation = 0.5 * torch.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], dim=1)
    vector = torch.cat([rotation, delta[:, :3, 3]], dim=1)
    return vector - vector.detach()


def icp_consistency(
    moved_target: Tensor, source_cloud: Tensor, ego_motion: Tensor, n_iters: int = 10
) -> tuple[Tensor, Tensor]:
    """vid2depth's two ICP terms for one pair (see the module docstring for the gradient rule).

    Args:
        moved_target: (B, N, 3) target-frame cloud moved into the source frame by ``ego_motion``.
        source_cloud: (B, M, 3) source-frame cloud (receives no gradient).
        ego_motion: (B, 4, 4) the transform that moved the target cloud (receives the transform term's
            gradient).
        n_iters: ICP iterations.

    Returns:
        transform_term: scalar ``mean|xi'|`` over batch and the 6 components.
        residual_term: scalar ``mean|r|`` over batch, points and coordinates.
    """
    correction, residual = icp(moved_target, source_cloud.detach(), n_iters)
    xi = transform_to_vector(correction.detach())
    transform_term = (xi - left_perturbation(ego_motion)).abs().mean()
    return transform_term, residual.abs().mean()


@LOSSES.register("icp")
class ICPLoss(Loss):
    """``weight * sum_s (1/2^s) sum_f (mean|T'| + mean|r|)`` over the sources ``f`` and the chosen scales.

    Args:
        weight: icp_weight (vid2depth: 0.1).
        n_iters: ICP iterations per pair.
        n_c: vertical grid interval in rows for subsampling both clouds.
        n_r: horizontal grid interval in columns.
        frame_ids: frame ids of the batch; 0 is the target, every other id a source.
        scales: depth scales ``s`` to evaluate, each with ``("inv_K", s)`` (vid2depth: all four).
    """

    needs = frozenset({DEPTH_ALL_FRAMES})

    def __init__(
        self,
        *,
        weight: float = 0.1,
        n_iters: int = 10,
        n_c: int = 4,
        n_r: int = 4,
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
        self.sources = check_frame_ids(frame_ids, "icp")
        self.weight = weight
        self.n_iters = n_iters
        self.n_c = n_c
        self.n_r = n_r

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"icp": weighted loss}``; reads ``("depth", f, s)``, ``("T", 0, f)`` and ``("inv_K", s)``."""
        total = None
        for s in self.scales:
            inv_K = full_precision(fetch(batch, ("inv_K", s), "batch", "icp"))
            with torch.autocast(device_type=inv_K.device.type, enabled=False):
                term = self._scale_loss(outputs, inv_K, s) / 2**s
            total = term if total is None else total + term
        return {"icp": self.weight * total}

    def _scale_loss(self, outputs: dict, inv_K: Tensor, s: int) -> Tensor:
        """Scalar ``sum_f (mean|T'| + mean|r|)`` at scale ``s``."""
        depth_target = full_precision(fetch(outputs, ("depth", 0, s), "outputs", "icp"))
        height, width = depth_target.shape[-2:]
        m_c, m_r = draw_grid_offsets(self.n_c, self.n_r, height, width)
        target_cloud = sample_grid(backproject(depth_target, inv_K), self.n_c, self.n_r, m_c, m_r)
        total = None
        for f in self.sources:
            ego_motion = full_precision(fetch(outputs, ("T", 0, f), "outputs", "icp"))
            depth_source = full_precision(fetch(outputs, ("depth", f, s), "outputs", "icp"))
            source_cloud = sample_grid(backproject(depth_source, inv_K), self.n_c, self.n_r, m_c, m_r)
            moved = transform_points(ego_motion, target_cloud)
            transform_term, residual_term = icp_consistency(
                moved.transpose(1, 2), source_cloud.transpose(1, 2), ego_motion, self.n_iters
            )
            total = transform_term + residual_term if total is None else total + transform_term + residual_term
        return total
