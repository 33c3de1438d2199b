"""KITTI Eigen depth evaluation with the community protocol's exact constants.

Protocol (monodepth2's ``evaluate_depth.py``; FIDELITY.md, Evaluation), per test image:

1. resize the predicted *disparity* to the ground-truth size with bilinear interpolation (``cv2.resize``,
   pixel centres at half-integers), then ``depth = 1 / disparity``;
2. keep pixels with ``MIN_DEPTH < gt < MAX_DEPTH`` inside the Garg crop (with the depth-annotated ground
   truth of ``eigen_benchmark``: every pixel with ``gt > 0``, no crop, as monodepth2 does; see
   :func:`plgin_train.eval.gt_export.evaluation_protocol`);
3. median scaling ``ratio = median(gt) / median(pred)`` (monocular models), or a fixed ``scale_factor``
   (e.g. 5.4 for stereo-trained models); the ratios are reported as their median and the std of
   ``ratios / median``;
4. clamp the scaled prediction to ``[MIN_DEPTH, MAX_DEPTH]``;
5. the seven metrics of :func:`compute_depth_errors`; the reported numbers are the mean over images.

The metrics are computed in float64 (the reference code stays in float32); the difference is below the
third decimal that tables report.

A model is scored by :func:`evaluate_model_depth` (its predictions from :mod:`plgin_train.eval.predict`, next
to the constant depth map's); everything else here works on saved predictions and needs no model code.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from plgin_train.data.splits import parse_line, read_split
from plgin_train.device import DEVICE_CHOICES, resolve_device
from plgin_train.errors import add_debug_flag, one_line_errors

MIN_DEPTH = 1e-3
MAX_DEPTH = 80.0
#: Garg et al.'s crop as fractions of the ground-truth height and width: rows [top, bottom), cols [left, right).
GARG_CROP_ROWS = (0.40810811, 0.99189189)
GARG_CROP_COLS = (0.03594771, 0.96405229)
#: The reported metrics, in the column order of the papers' tables.
METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")


def garg_crop_mask(height: int, width: int) -> np.ndarray:
    """The Garg crop of an ``height x width`` ground-truth map.

    The bounds are the fractions times the size, truncated to int32 as in the community code: for 375 x 1242
    rows 153..370 and columns 44..1196 are kept.

    Returns:
        (height, width) bool, True inside the crop.
    """
    top, bottom = (np.array(GARG_CROP_ROWS) * height).astype(np.int32)
    left, right = (np.array(GARG_CROP_COLS) * width).astype(np.int32)
    mask = np.zeros((height, width), dtype=bool)
    mask[top:bottom, left:right] = True
    return mask


def compute_depth_errors(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """The seven Eigen metrics of matched depths.

    ``abs_rel = mean(|gt - p| / gt)``, ``sq_rel = mean((gt - p)^2 / gt)``, ``rmse = sqrt(mean((gt - p)^2))``,
    ``rmse_log = sqrt(mean((ln gt - ln p)^2))``, ``a_k = mean(max(gt / p, p / gt) < 1.25^k)``.

    Args:
        gt: (N,) positive ground-truth depths.
        pred: (N,) positive predicted depths.
    """
    gt = np.asarray(gt, dtype=np.float64)
    pred = np.asarray(pred, dtype=np.float64)
    if gt.ndim != 1 or gt.shape != pred.shape or gt.size == 0:
        raise ValueError(f"gt and pred must be non-empty 1-D arrays of one length, got {gt.shape} and {pred.shape}")
    thresh = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_rel": float(np.mean(np.abs(diff) / gt)),
        "sq_rel": float(np.mean(diff**2 / gt)),
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
    }


def _check_scaling(median_scaling: bool, scale_factor: float) -> None:
    if median_scaling and scale_factor != 1.0:
        raise ValueError(f"scale_factor={scale_factor} is only used without median scaling (median_scaling=False)")
    if not scale_factor > 0:
        raise ValueError(f"scale_factor must be positive, got {scale_factor}")


def evaluate_depth_maps(
    gt_depths: Sequence[np.ndarray],
    pred_disps: Sequence[np.ndarray] | np.ndarray,
    median_scaling: bool = True,
    scale_factor: float = 1.0,
    garg_crop: bool = True,
    min_depth: float = MIN_DEPTH,
    max_depth: float = MAX_DEPTH,
    cap_gt: bool = True,
    regions: Mapping[str, Sequence[np.ndarray]] | None = None,
    per_image: bool = False,
) -> dict[str, Any]:
    """Evaluate predicted disparities against sparse ground truth with the Eigen protocol (module docstring).

    Args:
        gt_depths: N maps (H_i, W_i) in metres, 0 (or anything outside (min_depth, max_depth)) = no point.
        pred_disps: N disparities (h, w) (or one (N, h, w) array), ``1 / depth`` at any positive scale (for a
            checkpoint, :func:`plgin_train.eval.predict.evaluation_disparity`: monodepth2's scaled disparity,
            not its sigmoid); each is resized to its ground-truth map.
        median_scaling: per-image median scaling; otherwise every prediction is multiplied by ``scale_factor``.
        scale_factor: fixed scale, only with ``median_scaling=False``.
        garg_crop: restrict to the Garg crop.
        min_depth, max_depth: the clamp of the scaled prediction and, with ``cap_gt``, the open range of
            ground-truth depths that are scored.
        cap_gt: score only ``min_depth < gt < max_depth``; False scores every ``gt > 0`` (monodepth2's
            protocol for the depth-annotated ground truth).
        regions: ``{name: N bool masks (H_i, W_i)}`` (e.g. :func:`load_region_masks`): each region is also
            scored alone, on the scored pixels inside its mask, with the image's scale from all its scored
            pixels (the prediction the whole-image metrics judge, looked at in one part of the image).
        per_image: also return each image's metrics.

    Returns:
        The mean of the seven metrics over images, ``n_images``, ``median_scale`` (the median of the
        per-image ratios; ``scale_factor`` without median scaling) and ``scale_std`` (std of
        ``ratios / median_scale``; 0 without median scaling). With ``regions``, ``regions[name]``: the seven
        metrics and ``log_bias`` (the mean of ``ln(scaled prediction / gt)``: above 0 where the region is
        predicted too far relative to the rest of its image) averaged over the images with at least one
        scored pixel in the region, ``n_images`` (those images) and ``n_pixels`` (their scored pixels in it).
        With ``per_image``, ``per_image`` (``{metric: N values}``) and, with ``regions``, ``regions_per_image``
        (``{name: {metric: N values}}``, NaN for an image without a scored pixel in the region).

    Raises:
        ValueError: on a length mismatch, a non-2-D map, a NaN/inf or non-positive disparity, or an image
            without a valid ground-truth pixel; the message names the image index.
    """
    _check_scaling(median_scaling, scale_factor)
    if len(gt_depths) != len(pred_disps):
        raise ValueError(
            f"{len(pred_disps)} predicted disparities for {len(gt_depths)} ground-truth depth maps: "
            "expected one prediction per test image"
        )
    if len(gt_depths) == 0:
        raise ValueError("no images to evaluate")
    regions = dict(regions or {})
    for name, masks in regions.items():
        if len(masks) != len(gt_depths):
            raise ValueError(f"region {name!r}: {len(masks)} masks for {len(gt_depths)} ground-truth depth maps")
    errors = []
    region_errors: dict[str, list[dict[str, float] | None]] = {name: [] for name in regions}
    ratios = []
    for index, (gt, disp) in enumerate(zip(gt_depths, pred_disps)):
        gt = np.asarray(gt)
        disp = np.asarray(disp)
        if gt.ndim != 2 or disp.ndim != 2:
            raise ValueError(
                f"image {index}: ground truth and disparity must be 2-D maps, got {gt.shape} and {disp.shape}"
            )
        if not np.all(np.isfinite(disp)):
            raise ValueError(f"image {index}: predicted disparity contains NaN or inf")
        if not np.all(disp > 0):
            raise ValueError(f"image {index}: predicted disparity has non-positive values (min {disp.min():g})")
        gt_height, gt_width = gt.shape
        # cv2.resize works in the array's float type; the reference resizes float32 disparities.
        disp = disp.astype(np.float64 if disp.dtype == np.float64 else np.float32)
        pred_depth = 1.0 / cv2.resize(disp, (gt_width, gt_height), interpolation=cv2.INTER_LINEAR).astype(np.float64)
        mask = (gt > min_depth) & (gt < max_depth) if cap_gt else gt > 0
        if garg_crop:
            mask &= garg_crop_mask(gt_height, gt_width)
        if not mask.any():
            valid = f"in ({min_depth}, {max_depth})" if cap_gt else "> 0"
            raise ValueError(f"image {index}: no valid ground-truth pixel ({valid} and the crop)")
        gt_valid = gt[mask].astype(np.float64)
        pred_valid = pred_depth[mask]
        if median_scaling:
            ratio = np.median(gt_valid) / np.median(pred_valid)
            ratios.append(ratio)
        else:
            ratio = scale_factor
        pred_valid = np.clip(pred_valid * ratio, min_depth, max_depth)
        errors.append(compute_depth_errors(gt_valid, pred_valid))
        for name, masks in regions.items():
            region = np.asarray(masks[index])
            if region.shape != gt.shape:
                raise ValueError(f"image {index}: region {name!r} mask is {region.shape}, its ground truth {gt.shape}")
            inside = region.astype(bool)[mask]
            if not inside.any():
                region_errors[name].append(None)
                continue
            gt_region, pred_region = gt_valid[inside], pred_valid[inside]
            region_errors[name].append(
                dict(
                    compute_depth_errors(gt_region, pred_region),
                    n_pixels=int(inside.sum()),
                    log_bias=float(np.mean(np.log(pred_region / gt_region))),
                )
            )
    result: dict[str, Any] = {name: float(np.mean([m[name] for m in errors])) for name in METRIC_NAMES}
    result["n_images"] = len(errors)
    if regions:
        result["regions"] = {name: _region_means(rows) for name, rows in region_errors.items()}
    if per_image:
        result["per_image"] = {name: [m[name] for m in errors] for name in METRIC_NAMES}
        if regions:
            result["regions_per_image"] = {
                region: {name: [np.nan if m is None else m[name] for m in rows] for name in METRIC_NAMES}
                for region, rows in region_errors.items()
            }
    if median_scaling:
        median_ratio = float(np.median(ratios))
        result["median_scale"] = median_ratio
        result["scale_std"] = float(np.std(np.array(ratios) / median_ratio))
    else:
        result["median_scale"] = float(scale_factor)
        result["scale_std"] = 0.0
    return result


def _region_means(rows: Sequence[dict[str, float] | None]) -> dict[str, float]:
    """The mean metrics over the images that have pixels in a region (NaN when none has), their count and pixels."""
    present = [row for row in rows if row is not None]
    means = {
        name: float(np.mean([row[name] for row in present])) if present else float("nan")
        for name in (*METRIC_NAMES, "log_bias")
    }
    return {**means, "n_images": len(present), "n_pixels": int(sum(row["n_pixels"] for row in present))}


def depth_bin_regions(gt_depths: Sequence[np.ndarray], edges: Sequence[float]) -> dict[str, list[np.ndarray]]:
    """Regions of :func:`evaluate_depth_maps` by ground-truth depth: ``"lo-hi m"`` holds ``lo <= gt < hi`` for
    each pair of consecutive ``edges`` (increasing), e.g. ``(0, 10, 20, 40, 80)``: where in depth errors sit."""
    edges = [float(e) for e in edges]
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
        raise ValueError(f"depth bin edges must be at least two increasing values, got {edges}")
    return {
        f"{lo:g}-{hi:g} m": [(np.asarray(g) >= lo) & (np.asarray(g) < hi) for g in gt_depths]
        for lo, hi in zip(edges, edges[1:])
    }


def cross_regions(
    first: Mapping[str, Sequence[np.ndarray]], second: Mapping[str, Sequence[np.ndarray]]
) -> dict[str, list[np.ndarray]]:
    """Every intersection of a region of ``first`` with one of ``second``, named ``"<first>, <second>"`` (e.g.
    ``"static, 40-80 m"`` from :func:`load_region_masks` and :func:`depth_bin_regions`), for each image."""
    return {
        f"{a}, {b}": [np.asarray(m) & np.asarray(n) for m, n in zip(masks_a, masks_b)]
        for a, masks_a in first.items()
        for b, masks_b in second.items()
    }


#: The region of :func:`load_region_masks` and its complement in the scored pixels.
MOVING_REGION, STATIC_REGION = "moving", "static"


def region_mask_path(mask_root: str | Path, line: str, name: str = MOVING_REGION) -> Path:
    """Mask file of a raw split line: ``<mask_root>/<folder>/<name>_0{2,3}/<frame:010d>.png`` (the camera of the
    line's side; the layout the synthetic data writes under ``synthetic_gt``)."""
    folder, frame, side = parse_line(line)
    return Path(mask_root) / folder / f"{name}_0{2 if side == 'l' else 3}" / f"{frame:010d}.png"


def load_region_masks(
    mask_root: str | Path, lines: Sequence[str], name: str = MOVING_REGION
) -> dict[str, list[np.ndarray]]:
    """Masks of the test lines for :func:`evaluate_depth_maps`' ``regions``: ``name`` (a pixel is in it where its
    8-bit mask is above 127) and ``static``, everything else.

    Raises:
        FileNotFoundError: a mask file is missing (its path is named).
        ValueError: a mask file cannot be read.
    """
    inside = []
    for line in lines:
        path = region_mask_path(mask_root, line, name)
        if not path.is_file():
            raise FileNotFoundError(f"region mask not found: {path} (split line {line!r})")
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise ValueError(f"unreadable region mask: {path}")
        inside.append(mask > 127)
    return {name: inside, STATIC_REGION: [~mask for mask in inside]}


def has_region_masks(mask_root: str | Path, lines: Sequence[str], name: str = MOVING_REGION) -> bool:
    """Whether every line has its mask under ``mask_root`` (:func:`region_mask_path`)."""
    return bool(lines) and all(region_mask_path(mask_root, line, name).is_file() for line in lines)


#: Relative distance to a depth bound within which :func:`depth_range_fractions` counts a pixel as at the bound.
RANGE_TOLERANCE = 0.01


def depth_range_fractions(
    pred_depths: np.ndarray | Sequence[np.ndarray],
    min_depth: float,
    max_depth: float,
    tolerance: float = RANGE_TOLERANCE,
) -> dict[str, float]:
    """Fractions of predicted pixels at the ends of the network's depth range: the clipping signals.

    A network whose output is squashed into ``[min_depth, max_depth]`` (monodepth2's sigmoid) can push pixels
    against a bound, where they stop receiving a useful gradient; median-scaled metrics hide this. Counted on
    the unscaled prediction at the network's resolution, over every pixel (not only those with ground truth).

    Args:
        pred_depths: N maps (h, w) (or one (N, h, w) array) of predicted depth in the network's units.
        min_depth, max_depth: the network's bounds (:func:`depth_bounds`).
        tolerance: relative distance: ``depth <= min_depth (1 + tolerance)`` is at the lower bound,
            ``depth >= max_depth (1 - tolerance)`` at the upper one.

    Returns:
        ``at_min_depth`` and ``at_max_depth``, fractions in [0, 1] of all pixels of all maps.
    """
    if not 0 < min_depth < max_depth:
        raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth} and {max_depth}")
    values = np.concatenate([np.asarray(d, dtype=np.float64).ravel() for d in pred_depths])
    if values.size == 0:
        raise ValueError("no predicted depth to count")
    return {
        "at_min_depth": float(np.mean(values <= min_depth * (1.0 + tolerance))),
        "at_max_depth": float(np.mean(values >= max_depth * (1.0 - tolerance))),
    }


def depth_bounds(depth_net: torch.nn.Module) -> tuple[float, float]:
    """``(min_depth, max_depth)`` a depth network can output: its ``min_depth`` / ``max_depth`` (monodepth2's
    ``disp_to_depth``), or ``1 / (alpha + beta)`` / ``1 / beta`` for ``alpha * sigmoid + beta`` disparities
    (DispNet).

    Raises:
        ValueError: the network has neither pair of attributes.
    """
    if hasattr(depth_net, "min_depth") and hasattr(depth_net, "max_depth"):
        return float(depth_net.min_depth), float(depth_net.max_depth)
    if hasattr(depth_net, "alpha") and hasattr(depth_net, "beta"):
        return 1.0 / (float(depth_net.alpha) + float(depth_net.beta)), 1.0 / float(depth_net.beta)
    raise ValueError(f"{type(depth_net).__name__} has no depth bounds (min_depth/max_depth or alpha/beta)")


def _depth_errors_torch(gt: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
    """:func:`compute_depth_errors` on (N,) tensors; returns (7,) in ``METRIC_NAMES`` order."""
    thresh = torch.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return torch.stack(
        [
            (diff.abs() / gt).mean(),
            (diff**2 / gt).mean(),
            (diff**2).mean().sqrt(),
            ((gt.log() - pred.log()) ** 2).mean().sqrt(),
            (thresh < 1.25).to(gt.dtype).mean(),
            (thresh < 1.25**2).to(gt.dtype).mean(),
            (thresh < 1.25**3).to(gt.dtype).mean(),
        ]
    )


def depth_metrics_batch(
    gt: torch.Tensor | Sequence[torch.Tensor],
    pred_depth: torch.Tensor,
    median_scaling: bool = True,
    scale_factor: float = 1.0,
    garg_crop: bool = True,
    min_depth: float = MIN_DEPTH,
    max_depth: float = MAX_DEPTH,
) -> dict[str, float]:
    """The Eigen protocol on a batch of tensors, for validation during training.

    Same steps as :func:`evaluate_depth_maps`, image by image at each image's own ground-truth size (a KITTI
    batch mixes dates, whose images differ in size): the disparity ``1 / pred_depth`` is resized bilinearly
    (``align_corners=False``, which matches ``cv2.resize``) to that ground truth's size and inverted; the
    median is the interpolated one (``torch.quantile(x, 0.5)``, like ``np.median``), not ``torch.median``'s
    lower value. Computed on the inputs' device in their dtype promoted to at least float32.

    Args:
        gt: the batch's ``"depth_gt"``: a list of (1, H_i, W_i) ground-truth depths (``collate_batch``), or
            one (B, 1, H, W) tensor; 0 = no point.
        pred_depth: (B, 1, h, w) predicted depth (e.g. ``("depth", 0, 0)``), positive.

    Returns:
        The batch mean of each metric and ``n_images`` = B, so that callers can accumulate
        ``sum(metric * n_images) / sum(n_images)``.
    """
    _check_scaling(median_scaling, scale_factor)
    gts = list(gt)
    if pred_depth.dim() != 4 or pred_depth.shape[1] != 1 or any(g.dim() != 3 or g.shape[0] != 1 for g in gts):
        shapes = sorted({tuple(g.shape) for g in gts})
        raise ValueError(
            f"gt must be (1, H, W) per image and pred_depth (B, 1, H, W), got {shapes} and {tuple(pred_depth.shape)}"
        )
    if len(gts) != pred_depth.shape[0]:
        raise ValueError(f"batch sizes differ: gt has {len(gts)} images, pred_depth {pred_depth.shape[0]}")
    dtype = torch.promote_types(pred_depth.dtype, torch.float32)
    pred_depth = pred_depth.detach().to(dtype)
    bad = ~(torch.isfinite(pred_depth) & (pred_depth > 0)).flatten(1).all(dim=1)
    if bad.any():
        index = int(bad.nonzero()[0, 0])
        raise ValueError(f"image {index}: predicted depth contains NaN, inf or non-positive values")
    errors = []
    crops: dict[tuple[int, int], torch.Tensor] = {}
    for index, gt_image in enumerate(gts):
        gt_image = gt_image.detach().to(device=pred_depth.device, dtype=dtype)[0]
        height, width = gt_image.shape
        disp = F.interpolate(
            1.0 / pred_depth[index : index + 1], size=(height, width), mode="bilinear", align_corners=False
        )
        mask = (gt_image > min_depth) & (gt_image < max_depth)
        if garg_crop:
            if (height, width) not in crops:
                crops[height, width] = torch.from_numpy(garg_crop_mask(height, width)).to(mask.device)
            mask &= crops[height, width]
        gt_valid = gt_image[mask]
        if gt_valid.numel() == 0:
            raise ValueError(f"image {index}: no valid ground-truth pixel (in ({min_depth}, {max_depth}) and the crop)")
        pred_valid = 1.0 / disp[0, 0][mask]
        ratio = torch.quantile(gt_valid, 0.5) / torch.quantile(pred_valid, 0.5) if median_scaling else scale_factor
        errors.append(_depth_errors_torch(gt_valid, (pred_valid * ratio).clamp(min_depth, max_depth)))
    means = torch.stack(errors).mean(dim=0).tolist()
    result = dict(zip(METRIC_NAMES, means))
    result["n_images"] = len(gts)
    return result


def format_depth_row(metrics: dict[str, float]) -> str:
    """A header and a row of the seven metrics in the tables' column order, 3 decimals."""
    missing = [name for name in METRIC_NAMES if name not in metrics]
    if missing:
        raise KeyError(f"metrics lack {', '.join(missing)} (expected {', '.join(METRIC_NAMES)})")
    header = " | ".join(f"{name:>8}" for name in METRIC_NAMES)
    row = " | ".join(f"{metrics[name]:8.3f}" for name in METRIC_NAMES)
    return f"{header}\n{row}"


# ------------------------------------------------------------------------------------------ models
def evaluate_model_depth(
    model: torch.nn.Module,
    cfg: Any,
    split: str,
    device: torch.device | str,
    batch_size: int = 8,
    progress: bool = True,
    gt_depths: Sequence[np.ndarray] | None = None,
    protocol: dict[str, Any] | None = None,
    regions: dict[str, Sequence[np.ndarray]] | None = None,
    per_image: bool = False,
) -> dict[str, Any]:
    """Eigen-protocol metrics of ``model`` on ``split``'s test files, and of the constant depth map on the same
    ground truth: the evaluation behind ``eval.after_training``, ``reproduce`` and ``compare``.

    The constant map, after per-image median scaling, is the best constant depth map: the floor a trained model
    must clearly beat. The failure signals that median scaling hides are reported too: the median scale
    GT / prediction and its spread (``median_scale``, ``scale_std``) and, for a network with depth bounds, the
    fractions of predicted pixels at them (``at_min_depth``, ``at_max_depth``,
    :func:`depth_range_fractions`).

    Args:
        model, cfg: the model (eval mode is set here) and its config (data settings, resolution).
        split: split name or folder whose ``test_files.txt`` is predicted.
        device: where the model runs.
        batch_size: images per network pass.
        progress: show a tqdm bar.
        gt_depths: the ground-truth maps of the split's test lines in order (e.g. an exported ``gt_depths.npz``,
            :func:`plgin_train.eval.gt_export.load_gt_depths`); None projects the dataset's Velodyne scans with
            ``data.gt_depth_source`` / ``data.gt_rounding``.
        protocol: keyword options of :func:`evaluate_depth_maps` (the mask of
            :func:`plgin_train.eval.gt_export.evaluation_protocol`); None is the Eigen protocol's.
        regions: region masks of the test lines (:func:`load_region_masks`,
            :func:`split_region_masks`): the model is also scored inside each.
        per_image: also return each image's metrics, the model's and the constant map's.

    Returns:
        :func:`evaluate_depth_maps`'s result for the model (with ``regions``,
        ``per_image`` and ``regions_per_image`` as asked), the bound fractions, and ``constant_baseline``: the
        constant map's result (with its ``per_image`` as asked; never per region).
    """
    from plgin_train.eval.predict import predict_split_disparities  # the model code, only when models are run

    protocol = dict(protocol or {})
    disps, loaded = predict_split_disparities(
        model, cfg, split, device, batch_size, progress=progress, load_depth=gt_depths is None
    )
    gts = list(loaded if gt_depths is None else gt_depths)
    metrics: dict[str, Any] = evaluate_depth_maps(gts, disps, **protocol, regions=regions, per_image=per_image)
    try:
        metrics.update(depth_range_fractions(1.0 / disps, *depth_bounds(model.depth_net)))
    except ValueError:
        pass  # a network without depth bounds has no fraction at them
    metrics["constant_baseline"] = evaluate_depth_maps(gts, np.ones_like(disps), **protocol, per_image=per_image)
    return metrics


def split_region_masks(cfg: Any, split: str) -> dict[str, list[np.ndarray]] | None:
    """The moving / static masks of a split's test lines when ``<data.path>/synthetic_gt`` holds one for every
    line (:func:`has_region_masks`), else None."""
    mask_root = Path(cfg.data.path).expanduser() / "synthetic_gt"
    lines = read_split(split, "test")
    return load_region_masks(mask_root, lines) if has_region_masks(mask_root, lines) else None


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``scripts/evaluate_depth.py``."""
    parser = argparse.ArgumentParser(description="Evaluate depth predictions on a KITTI split (Eigen protocol).")
    parser.add_argument("--data_path", type=Path, help="KITTI raw root (needed for --checkpoint and GT export)")
    parser.add_argument("--split", default="eigen", help="split name under splits/ or a split folder")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", help="run folder or checkpoint file to predict with")
    source.add_argument("--pred_disps", type=Path, help=".npy (N, h, w) disparities (1 / depth), one per test line")
    parser.add_argument("--gt", type=Path, help="ground-truth .npz (default: the export location of the split)")
    parser.add_argument(
        "--depth_source",
        choices=("lidar_x", "camera_z", "annotated"),
        default=None,
        help="GT source (exported on the fly if missing) and so the protocol: lidar_x (default; "
        "published Eigen numbers), camera_z, or annotated (depth PNGs, value / 256, every "
        "gt > 0 without the Garg crop; the default for eigen_benchmark)",
    )
    parser.add_argument(
        "--rounding",
        choices=("monodepth2", "round"),
        default="monodepth2",
        help="GT pixel rounding when exporting on the fly",
    )
    parser.add_argument("--json", type=Path, help="write the metrics to this JSON file")
    parser.add_argument("--post_process", action="store_true", help="average with flipped predictions (--checkpoint)")
    parser.add_argument("--save_pred", type=Path, help="save the evaluated disparities (1 / depth) to this .npy")
    parser.add_argument("--no_median_scaling", action="store_true", help="use --scale_factor instead of medians")
    parser.add_argument("--scale_factor", type=float, default=1.0, help="fixed scale with --no_median_scaling")
    parser.add_argument("--device", default="auto", help=DEVICE_CHOICES)
    parser.add_argument("--batch_size", type=int, default=16)
    parser.add_argument(
        "--regions",
        action="store_true",
        help="also score the pixels inside and outside each test image's mask "
        "(MASK_ROOT/<folder>/<mask_name>_0{2,3}/<frame>.png), e.g. the synthetic data's "
        "moving cars",
    )
    parser.add_argument(
        "--mask_root", type=Path, help="folder of the --regions masks (default: DATA_PATH/synthetic_gt)"
    )
    parser.add_argument(
        "--mask_name", default=MOVING_REGION, help="mask folder prefix and region name (default moving)"
    )
    parser.add_argument(
        "--depth_bins",
        type=lambda t: [float(v) for v in t.split(",")],
        metavar="EDGES",
        help="also score the pixels of each ground-truth depth bin, e.g. 0,10,20,40,80 (metres); with "
        "--regions also each region's pixels per bin",
    )
    add_debug_flag(parser)
    return parser


def run_depth_evaluation(args: argparse.Namespace) -> dict:
    """Load or export the ground truth, obtain the disparities, evaluate; returns the JSON payload."""
    from plgin_train.eval.gt_export import (
        default_depth_source,
        default_gt_path,
        evaluation_protocol,
        export_gt_depths,
        load_gt_depths,
    )

    if args.post_process and args.checkpoint is None:
        raise ValueError("--post_process needs --checkpoint (it predicts on flipped images)")
    if args.scale_factor != 1.0 and not args.no_median_scaling:
        raise ValueError("--scale_factor is only used with --no_median_scaling")
    lines = read_split(args.split, "test")
    n_lines = len(lines)
    regions = None
    if args.regions:
        mask_root = args.mask_root
        if mask_root is None:
            if args.data_path is None:
                raise ValueError("--regions needs --mask_root or --data_path (masks under DATA_PATH/synthetic_gt)")
            mask_root = args.data_path / "synthetic_gt"
        regions = load_region_masks(mask_root, lines, args.mask_name)
    elif args.mask_root is not None:
        raise ValueError("--mask_root is only used with --regions")
    depth_source = args.depth_source or default_depth_source(args.split)
    gt_path = args.gt if args.gt is not None else default_gt_path(args.split, depth_source, args.rounding)
    if not gt_path.is_file():
        if args.data_path is None:
            raise ValueError(f"ground truth {gt_path} does not exist; pass --data_path to export it")
        print(
            f"ground truth {gt_path} not found: exporting it from {args.data_path} "
            f"(depth_source={depth_source}, rounding={args.rounding})"
        )
        export_gt_depths(args.data_path, args.split, gt_path, depth_source, args.rounding)
    gt_depths = load_gt_depths(gt_path)
    if len(gt_depths) != n_lines:
        raise ValueError(f"{gt_path} holds {len(gt_depths)} maps but split '{args.split}' has {n_lines} test lines")
    if args.depth_bins is not None:
        bins = depth_bin_regions(gt_depths, args.depth_bins)
        # With masks too, each mask region is also split by depth ("static, 40-80 m").
        regions = {**(regions or {}), **bins, **cross_regions(regions or {}, bins)}

    if args.checkpoint is not None:
        if args.data_path is None:
            raise ValueError("--checkpoint needs --data_path (the test images)")
        from plgin_train.eval.predict import predict_disparities  # the model code, only for --checkpoint

        device = resolve_device(args.device, option="--device")
        disps = predict_disparities(
            args.checkpoint, str(args.data_path), str(args.split), device, args.batch_size, args.post_process
        )
    else:
        if not args.pred_disps.is_file():
            raise FileNotFoundError(f"--pred_disps file not found: {args.pred_disps}")
        disps = np.load(args.pred_disps, allow_pickle=False)
        if disps.ndim != 3:
            raise ValueError(f"{args.pred_disps}: expected (N, h, w) disparities, got shape {disps.shape}")
    if args.save_pred is not None:
        args.save_pred.parent.mkdir(parents=True, exist_ok=True)
        np.save(args.save_pred, np.asarray(disps, dtype=np.float32))

    metrics = evaluate_depth_maps(
        gt_depths,
        disps,
        median_scaling=not args.no_median_scaling,
        scale_factor=args.scale_factor,
        **evaluation_protocol(depth_source),
        regions=regions,
    )
    return {
        "metrics": metrics,
        "split": str(args.split),
        "gt": str(gt_path),
        "depth_source": depth_source,
        "prediction": str(args.checkpoint if args.checkpoint is not None else args.pred_disps),
        "median_scaling": not args.no_median_scaling,
        "post_process": bool(args.post_process),
    }


def main(argv: Sequence[str] | None = None) -> dict:
    """``scripts/evaluate_depth.py``: print the table row, optionally write JSON; returns the JSON payload.

    Input errors exit with one line (``plgin_train.errors``) instead of a traceback.
    """
    args = build_parser().parse_args(argv)
    with one_line_errors(args.debug):
        result = run_depth_evaluation(args)
    metrics = result["metrics"]
    print(format_depth_row(metrics))
    if result["median_scaling"]:
        print(f"median scaling ratios: median {metrics['median_scale']:.3f}, std {metrics['scale_std']:.3f}")
    print(f"{metrics['n_images']} images")
    for name, region in metrics.get("regions", {}).items():
        if region["n_images"]:
            print(
                f"region {name}: {region['n_images']} images, {region['n_pixels']} scored pixels, "
                f"log bias {region['log_bias']:+.3f}"
            )
            print(format_depth_row(region).split("\n")[1])
        else:
            print(f"region {name}: no scored pixel")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result
