"""PLG-IN's Wasserstein consistency loss (WCL): Sinkhorn distance between point clouds of two views.

For the target frame A = 0 and each source frame B = f (Hirose et al. 2020, eq. (1)-(2))::

    Q_A^A = D_A K^-1 [u, v, 1]^T            Q_B^B likewise from D_B
    Q_A^B = T_{B->A} Q_B^B  (("T", f, 0))   Q_B^A = T_{A->B} Q_A^A  (("T", 0, f))
    L_wass = W~^2(Q_A^A, Q_A^B) + W~^2(Q_B^B, Q_B^A)

with ``W~^2`` the Sinkhorn cost of ``plgin_train.ot``. The clouds are subsampled on a regular
pixel grid (supplementary "Sparse Sampling"): every ``n_c``-th row and ``n_r``-th column, starting at random
offsets redrawn at every call, so that all pixels are covered over training; one grid per call and scale,
shared by both depth maps and all sources. ``n_c = n_r = 1`` uses every pixel.

Beyond the paper (all off by default, so that the paper's loss is reproduced exactly): the Sinkhorn backend
(``backend``: the paper's "unrolled", or the envelope-gradient "envelope", "online" and "keops" that make dense
clouds affordable; "online" truncates the negligible blocks of the cost, ``truncate``), eps-scaling
(``anneal``), early stopping (``tol``), unbalanced transport (``tau``) and ``mask_outside``, which drops the
points that project outside the other view (the paper's future work 2: those have no counterpart to be matched
with). docs/wcl.md describes the engine and every option.

Aggregation over the sources (``reduction``). The paper defines L_wass for one pair (A, B) and adds
``lambda_w L_wass``; it does not say how the pairs of a 3- or 5-frame sample combine, only that each baseline
keeps its original code's training process, including the choice of I_A and I_B. ``mean`` (the default) keeps
lambda_w the weight of one pair's L_wass whatever the number of sources, and matches monodepth2, whose
photometric term does not grow with the number of sources (a per-pixel minimum over them; the paper tunes
lambda_w on monodepth2 in its Table 3). ``sum`` is how the other baselines' codes accumulate every per-pair term
(Zhou et al.'s ``pixel_loss +=`` per source in SfMLearner.py, vid2depth's reconstruction and ICP terms per
pair, Gordon et al.'s per pair and direction): with it the ratio of WCL to their photometric term is the same
for 3- and 5-frame samples, so the Zhou, vid2depth and Gordon rows use it.

Scale-aware WCL (``normalize: mean_depth``, beyond the paper). ``W~^2`` is in squared metres: scaling the depths
and translations by ``k`` scales it by about ``k^2`` while the photometric terms do not change, so under
monocular scale ambiguity ``lambda_w L_wass`` rewards a smaller scene. With ``mean_depth`` both terms of a pair
(A, B) compare clouds divided by the pair's joint mean depth ``mean(D_A, D_B)`` on the sampled grid, per batch
item and inside the autograd graph (a detached normaliser would still reward shrinking); the loss is then
invariant to a global scale and ``eps`` (and ``tau``) are relative to the squared mean depth.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from plgin_train.geometry.camera import backproject, project, transform_points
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
from plgin_train.ot import check_options, check_truncate, keops_available, resolve_backend, sinkhorn_cost
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS

REDUCTIONS = ("mean", "sum")
NORMALIZERS = ("none", "mean_depth")
#: Default eps per normaliser: the paper's 1e-3 m^2, or relative, sqrt(1e-4) = 1 % of the mean depth.
DEFAULT_EPS = {"none": 1e-3, "mean_depth": 1e-4}


def inside_view(points: Tensor, K: Tensor, height: int, width: int) -> Tensor:
    """Which points a camera sees: in front of it and projecting into its ``height`` x ``width`` image.

    Args:
        points: (B, 3, N) points in the camera's frame.
        K: (B, 3, 3) or (B, 4, 4) intrinsics of that image size.
        height: image height; pixel centres are at integer coordinates, so the image spans [-0.5, H - 0.5].
        width: image width, likewise.

    Returns:
        (B, N) bool.
    """
    with torch.no_grad():
        pixels, z = project(points.unsqueeze(2), K)
        u, v = pixels[:, 0, 0], pixels[:, 1, 0]
        return (z[:, 0, 0] > 0) & (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5)


@LOSSES.register("wcl")
class WassersteinConsistencyLoss(Loss):
    """``weight * mean_s reduce_f mean_b L_wass``: eq. (2) per source and scale, averaged over the batch,
    reduced over the sources by ``reduction`` (mean or sum, see the module docstring for the choice), averaged
    over the chosen depth scales.

    The paper evaluates WCL on the finest depth only; ``scales`` is this loss's own choice of depth scales
    (not the model's scales, which the framework does not inject here), and a mean rather than a sum keeps
    ``weight`` comparable to the paper's lambda_w whatever the number of scales.

    Args:
        weight: lambda_w (paper: 7.0 Zhou et al., 2.0 vid2depth, 3.0 Gordon et al., 0.5 monodepth2).
        eps: Sinkhorn regularisation in m^2 (paper: 1e-3), or with ``normalize="mean_depth"`` relative to the
            squared mean depth; None: 1e-3, or 1e-4 with ``mean_depth`` (sqrt(eps) = 1 % of the mean depth).
        n_iters: Sinkhorn iterations (paper: 100).
        n_c: vertical grid interval in rows (paper: 16).
        n_r: horizontal grid interval in columns (paper: 4); 8 x 104 = 832 points at 128 x 416.
        scales: depth scales ``s`` to evaluate, each with ``("inv_K", s)``; default the finest.
        grad: the gradient of the dense backends: "unrolled" (the paper's back-propagation through the
            iterations, which the paper-row configs set) or "envelope"; ``backend``, when given, selects the
            backend.
        backend: "unrolled", "envelope", "online" (streamed, O(n) memory) or "keops" (needs pykeops);
            None: ``grad``.
        anneal: eps-scaling from the clouds' squared diameter down to ``eps`` with symmetric updates.
        anneal_iters: iterations of the eps schedule (default ``n_iters - 1``).
        tol: stop the iteration once the marginal L1 error is below ``tol`` (None: always ``n_iters``).
        tau: unbalanced transport with KL-relaxed marginals of strength ``tau`` in m^2, relative like ``eps`` with
            ``normalize="mean_depth"`` (None: balanced).
        mask_outside: drop from both terms the points that project outside the other view or behind it
            (needs ``("K", s)``).
        tile: points per block of the online backend (None: its default).
        fuse: online backend: fuse the blocks with ``torch.compile`` (None: where it works).
        truncate: online backend: skip the blocks of negligible terms, same result to rounding (None: for clouds
            of at least 128 points, so at the paper's 832).
        reduction: how the sources' losses combine: "mean" (default) or "sum".
        normalize: "none" (the paper) or "mean_depth": divide both clouds of each pair by the pair's joint mean
            depth (scale-invariant loss).
        frame_ids: frame ids of the batch; 0 is the target A, every other id a source B.
    """

    needs = frozenset({DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS})

    def __init__(
        self,
        *,
        weight: float = 0.5,
        eps: float | None = None,
        n_iters: int = 100,
        n_c: int = 16,
        n_r: int = 4,
        scales: Sequence[int] = (0,),
        grad: str = "unrolled",
        backend: str | None = None,
        anneal: bool = False,
        anneal_iters: int | None = None,
        tol: float | None = None,
        tau: float | None = None,
        mask_outside: bool = False,
        tile: int | None = None,
        fuse: bool | None = None,
        truncate: bool | None = None,
        reduction: str = "mean",
        normalize: str = "none",
        frame_ids: Sequence[int] = (0, -1, 1),
    ) -> None:
        super().__init__()
        if reduction not in REDUCTIONS:
            raise ValueError(f"wcl: reduction must be one of {', '.join(REDUCTIONS)}, got {reduction!r}")
        if normalize not in NORMALIZERS:
            raise ValueError(f"wcl: normalize must be one of {', '.join(NORMALIZERS)}, got {normalize!r}")
        if eps is None:
            eps = DEFAULT_EPS[normalize]
        self.backend = resolve_backend(grad, backend, "wcl")
        check_options(eps, n_iters, anneal, anneal_iters, tol, tau, tile, "wcl")
        check_truncate(self.backend, truncate, "wcl")
        if self.backend == "keops" and not keops_available():
            raise ImportError("wcl: backend 'keops' needs pykeops (pip install pykeops); 'online' needs nothing")
        check_grid(n_c, n_r, "wcl")
        self.scales = tuple(scales)
        if not self.scales or any(s < 0 for s in self.scales):
            raise ValueError(f"wcl: scales must be a non-empty list of scales >= 0, got {list(self.scales)}")
        self.sources = check_frame_ids(frame_ids, "wcl")
        self.weight = weight
        self.eps = eps
        self.n_iters = n_iters
        self.n_c = n_c
        self.n_r = n_r
        #: The gradient in use: "unrolled" (the paper's) or "envelope" (every other backend).
        self.grad = "unrolled" if self.backend == "unrolled" else "envelope"
        self.mask_outside = mask_outside
        self.reduction = reduction
        self.normalize = normalize
        self.options = {"anneal": anneal, "anneal_iters": anneal_iters, "tol": tol, "tau": tau}
        if self.backend == "online":
            self.options |= {"tile": tile, "fuse": fuse, "truncate": truncate}

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"wcl": weighted loss}``; reads ``("depth", f, s)``, ``("T", 0, f)``, ``("T", f, 0)``,
        ``("inv_K", s)`` and, with ``mask_outside``, ``("K", s)``."""
        per_scale = []
        for s in self.scales:
            # The outputs' intrinsics when the pose network learns them (Gordon et al.), else the calibration.
            K, inv_K = (full_precision(m) for m in fetch_intrinsics(batch, outputs, s, "wcl"))
            K = K if self.mask_outside else None
            with torch.autocast(device_type=inv_K.device.type, enabled=False):
                per_scale.append(self._scale_loss(outputs, inv_K, K, s))
        return {"wcl": self.weight * torch.stack(per_scale).mean()}

    def _scale_loss(self, outputs: dict, inv_K: Tensor, K: Tensor | None, s: int) -> Tensor:
        """Scalar ``reduce_f mean_b L_wass`` at scale ``s``."""
        depth_a = full_precision(fetch(outputs, ("depth", 0, s), "outputs", "wcl"))
        height, width = depth_a.shape[-2:]
        m_c, m_r = draw_grid_offsets(self.n_c, self.n_r, height, width)
        q_aa = sample_grid(backproject(depth_a, inv_K), self.n_c, self.n_r, m_c, m_r)
        firsts, seconds, first_masks, second_masks, scales = [], [], [], [], []
        for f in self.sources:
            depth_b = full_precision(fetch(outputs, ("depth", f, s), "outputs", "wcl"))
            q_bb = sample_grid(backproject(depth_b, inv_K), self.n_c, self.n_r, m_c, m_r)
            q_ab = transform_points(full_precision(fetch(outputs, ("T", f, 0), "outputs", "wcl")), q_bb)
            q_ba = transform_points(full_precision(fetch(outputs, ("T", 0, f), "outputs", "wcl")), q_aa)
            firsts += [q_aa, q_bb]
            seconds += [q_ab, q_ba]
            if self.normalize == "mean_depth":
                # The sampled depths are the clouds' z in their own cameras; one normaliser (B, 1, 1) per pair.
                joint = torch.cat([q_aa[:, 2], q_bb[:, 2]], dim=1).mean(dim=1)[:, None, None]
                scales += [joint, joint]
            if K is not None:
                # A's points that B sees (Q_B^A inside B) and B's points that A sees (Q_A^B inside A).
                seen_by_b = inside_view(q_ba, K, height, width)
                seen_by_a = inside_view(q_ab, K, height, width)
                first_masks += [seen_by_b, seen_by_a]
                second_masks += [seen_by_a, seen_by_b]
        masks = {}
        if K is not None:
            masks = {"x_mask": torch.cat(first_masks), "y_mask": torch.cat(second_masks)}
        x, y = torch.cat(firsts).transpose(1, 2), torch.cat(seconds).transpose(1, 2)
        if scales:
            scale = torch.cat(scales)
            x, y = x / scale, y / scale
        # All pairs of one scale have the same size, so one batched Sinkhorn call solves them together.
        cost = sinkhorn_cost(x, y, eps=self.eps, n_iters=self.n_iters, backend=self.backend, **self.options, **masks)
        pairs = depth_a.shape[0] * (len(self.sources) if self.reduction == "mean" else 1)
        return cost.sum() / pairs
