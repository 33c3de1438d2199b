"""Running trained models: load a checkpoint, predict depth of a split or of any images, predict ego-motion.

A checkpoint (``checkpoints/step_*.pt`` written during training) stores the resolved config, so the
architecture and the input resolution come from it; a run folder means its newest checkpoint. Checkpoints load
with ``weights_only=True`` (``plgin_train.checkpoint``): a file holding pickled objects is refused, not run.

Depth
    :func:`predict_disparities` / :func:`evaluate_model_depth` run a split's ``test_files.txt`` at the model's
    resolution; :func:`predict_images` runs any image files (any size) and writes depth, a colour map and a
    side-by-side picture per image (``scripts/predict.py``). Every one of them goes through
    :func:`evaluation_disparity`: the *evaluated disparity* is ``1 / depth_net.disp_to_depth(disp)`` of the
    network's scale-0 output, i.e. monodepth2's scaled disparity ``1/max + (1/min - 1/max) sigmoid`` for
    ``resnet_depth`` and the raw ``alpha sigmoid + beta`` for ``dispnet`` (whose depth is ``1 / disp``). It is
    the same conversion that gives validation its ``("depth", 0, 0)``, so validation and test score one depth.

Ego-motion on a KITTI odometry sequence (``<root>/sequences/NN/image_2/%06d.png``, every frame, in order)
    Poses follow ``poses/NN.txt``: the *relative pose* of step ``t`` is the pose of frame ``t + 1`` in frame
    ``t``'s coordinates, ``inv(P_t) @ P_{t+1}``, the map of camera-``t + 1`` points into camera ``t``
    (``("T", t + 1, t)`` in :mod:`plgin_train.schema` naming).

    * Pairwise networks (those with ``predict_pair``, e.g. ``resnet_pose``) see each consecutive pair
      ``(t, t + 1)`` in temporal order; ``predict_pair`` returns ``("T", t, t + 1)``, so the relative pose is
      its exact rigid inverse. A snippet is the chain ``Q_0 = I``, ``Q_{k+1} = Q_k @ rel_{i+k}``, which is what
      :func:`plgin_train.eval.pose.evaluate_pose` does with the relative poses.
    * Multi-frame networks (``posexpnet``, ``posecnn``) see a window of ``L`` frames
      ``t + a .. t + b`` (``a = min(frame_ids)``, ``b = max(frame_ids)``, contiguous ids) around a target ``t``
      and return ``("T", 0, f)`` for each source; ``inv(("T", 0, f))`` is the pose of frame ``t + f`` in the
      target's coordinates. Zhou et al.'s protocol evaluates those ``L``-frame windows directly:
      :func:`predict_snippet_poses` returns each window's poses in its first frame's coordinates (one window
      per target ``t = -a .. N - 1 - b``, i.e. one snippet starting at every frame, as in ``evaluate_pose``).
      :func:`predict_relative_poses` still returns ``N - 1`` relative poses for these networks, each taken
      from one window: the pair ``(t, t + 1)`` comes from the window whose target is ``t`` (then it is the
      network's direct target-to-next-frame estimate ``inv(("T", 0, 1))``), or, at the sequence ends and for
      windows without a ``+1`` source, from the nearest window holding both frames, as
      ``inv(A_{t-c}) @ A_{t+1-c}`` with ``A_f`` the window's poses in its target ``c``'s coordinates. Chaining
      these relative poses is therefore *not* Zhou's protocol (it mixes windows); use
      :func:`predict_snippet_poses` with a snippet ATE for that (``plgin_train.eval.pose.evaluate_pose_snippets``).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from torch.utils.data import DataLoader
from tqdm import tqdm

from plgin_train.checkpoint import CheckpointError, newest_checkpoint, read_checkpoint
from plgin_train.config import Config, config_from_dict
from plgin_train.constants import SNIPPET_LENGTH
from plgin_train.data.augment import resize_image
from plgin_train.data.build import build_dataset, collate_batch
from plgin_train.data.kitti import KittiOdomDataset, read_image
from plgin_train.device import DEVICE_CHOICES, resolve_device
from plgin_train.errors import add_debug_flag, one_line_errors
from plgin_train.model import DepthPoseModel, build_model
from plgin_train.registry import ConfigError
from plgin_train.visualize import colorize_disparity

#: File suffixes :func:`predict_images` picks up in a folder (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: Width of one ramp of :func:`post_process_disparity` as a fraction of the image width.
POST_PROCESS_RAMP = 0.05


# -------------------------------------------------------------------------------------------- checkpoints
def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or a run folder (its newest ``checkpoints/step_*.pt``).

    Raises:
        FileNotFoundError: nothing at ``path``, or a folder without ``checkpoints/step_*.pt``.
    """
    path = Path(path).expanduser()
    if path.is_file():
        return path
    found = newest_checkpoint(path)
    if found is None:
        raise FileNotFoundError(f"no checkpoint at {path} (expected a .pt file or a run folder with checkpoints/)")
    return found


def load_checkpoint_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[DepthPoseModel, Config]:
    """Rebuild the model from a checkpoint's saved config and load its weights (eval mode), on ``device``
    (:func:`plgin_train.device.resolve_device`).

    Raises:
        FileNotFoundError: see :func:`resolve_checkpoint`.
        CheckpointError: (a ``ValueError``) the file is unreadable, unsafe or foreign, lacks ``model`` /
            ``config``, or its weights do not fit the architecture of its own config.
    """
    file = resolve_checkpoint(path)
    state = read_checkpoint(file, required=("model", "config"))
    try:
        cfg = config_from_dict(state["config"])
    except ConfigError as error:
        raise CheckpointError(f"{file}: its saved config is not valid for this version: {error}") from None
    for spec in (cfg.model.depth, cfg.model.pose):
        spec.pop("pretrained", None)  # the weights come from the checkpoint, not ImageNet
    model = build_model(cfg)
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as error:
        first = str(error).strip().splitlines()[0]
        raise CheckpointError(f"{file}: the weights do not fit the model of its saved config: {first}") from None
    return model.to(resolve_device(device)).eval(), cfg


# ------------------------------------------------------------------------------------------- split depth
def evaluation_disparity(model: DepthPoseModel, image: torch.Tensor, post_process: bool = False) -> torch.Tensor:
    """The disparity the depth evaluation scores: the inverse of the depth network's own depth.

    ``1 / depth_net.disp_to_depth(disp)`` of the scale-0 output, so a network's depth range and output rule
    (``resnet_depth``: ``min_depth``, ``max_depth``; ``dispnet``: ``alpha``, ``beta``) reach the evaluator as
    they reach the losses and validation (``("depth", 0, 0)``). Resizing this disparity and inverting it is
    the evaluator's job (:func:`plgin_train.eval.depth.evaluate_depth_maps`).

    With ``post_process`` the mirrored image is predicted too and the two scaled disparities are merged by
    :func:`post_process_disparity`, as monodepth2 merges its ``disp_to_depth`` outputs.

    Args:
        model: the model, in eval mode.
        image: (B, 3, H, W) in [0, 1] at the model's resolution.
        post_process: merge with the prediction of the horizontally flipped image.

    Returns:
        (B, 1, H, W) positive disparity, ``1 / depth``.
    """

    def scaled(batch: torch.Tensor) -> torch.Tensor:
        return 1.0 / model.depth_net.disp_to_depth(model.predict_depth(batch)[0])

    disp = scaled(image)
    if post_process:
        disp = post_process_disparity(disp, scaled(torch.flip(image, dims=[3])))
    return disp


def post_process_disparity(
    disp: np.ndarray | torch.Tensor, disp_flipped: np.ndarray | torch.Tensor
) -> np.ndarray | torch.Tensor:
    """Merge a prediction with the prediction of the horizontally flipped image (monodepth2-style).

    With ``x = linspace(0, 1, W)`` over the columns, ``l_mask = 1 - clip(20 (x - 0.05), 0, 1)`` (1 on the left
    5 %, ramping to 0 at 10 %) and ``r_mask = l_mask`` mirrored; with ``r_disp`` the flipped prediction flipped
    back and ``mean = (disp + r_disp) / 2``::

        result = r_mask * disp + l_mask * r_disp + (1 - l_mask - r_mask) * mean

    so the left 5 % comes from the flipped prediction, the right 5 % from the plain one and the middle is the
    average. Why: disparity networks trained on stereo-like warps show a border artefact on one side of the
    image; the flipped prediction has it on the other side.

    Args:
        disp: (..., H, W) prediction of the image.
        disp_flipped: (..., H, W) prediction of the mirrored image, as predicted (still mirrored).

    Returns:
        (..., H, W), the same array type as the inputs.
    """
    if tuple(disp.shape) != tuple(disp_flipped.shape):
        raise ValueError(f"disp {tuple(disp.shape)} and disp_flipped {tuple(disp_flipped.shape)} differ in shape")
    width = disp.shape[-1]
    ramp_slope = 1.0 / POST_PROCESS_RAMP
    if isinstance(disp, torch.Tensor):
        r_disp = torch.flip(disp_flipped, dims=[-1])
        x = torch.linspace(0.0, 1.0, width, dtype=disp.dtype, device=disp.device)
        l_mask = 1.0 - (ramp_slope * (x - POST_PROCESS_RAMP)).clamp(0.0, 1.0)
        r_mask = torch.flip(l_mask, dims=[-1])
    else:
        r_disp = np.asarray(disp_flipped)[..., ::-1]
        x = np.linspace(0.0, 1.0, width)
        l_mask = 1.0 - np.clip(ramp_slope * (x - POST_PROCESS_RAMP), 0.0, 1.0)
        r_mask = l_mask[::-1]
    mean = 0.5 * (disp + r_disp)
    return r_mask * disp + l_mask * r_disp + (1.0 - l_mask - r_mask) * mean


@torch.no_grad()
def predict_split_disparities(
    model: DepthPoseModel,
    cfg: Config,
    split: str,
    device: torch.device | str,
    batch_size: int = 8,
    post_process: bool = False,
    progress: bool = True,
    data_path: str | None = None,
    load_depth: bool = False,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Evaluated disparities (N, h, w) (:func:`evaluation_disparity`) at the model's resolution for the
    split's test_files.txt, in file order.

    Returns:
        disparities, and the ``depth_gt`` maps of the dataset when ``load_depth`` (else an empty list).
    """
    data_cfg = cfg.data
    if data_path is not None:
        data_cfg = type(cfg.data)(**{**cfg.data.__dict__, "path": data_path})
    dataset = build_dataset(
        data_cfg, "test", is_train=False, load_depth=load_depth, frame_ids=[0], split=split, scales=[0]
    )
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0, collate_fn=collate_batch)
    model.eval()
    disps, gts = [], []
    for batch in tqdm(loader, desc="predicting", disable=not progress, dynamic_ncols=True):
        disp = evaluation_disparity(model, batch[("color", 0, 0)].to(device), post_process)
        disps.append(disp[:, 0].float().cpu().numpy())
        if load_depth:
            gts.extend(g[0].numpy() for g in batch["depth_gt"])
    return np.concatenate(disps, axis=0), gts


def predict_disparities(
    checkpoint: str | Path,
    data_path: str,
    split: str,
    device: str = "cpu",
    batch_size: int = 8,
    post_process: bool = False,
) -> np.ndarray:
    """(N, h, w) evaluated disparities (:func:`evaluation_disparity`) of a checkpoint on ``split``'s test files
    (used by scripts/evaluate_depth.py, whose ``--save_pred`` writes them: monodepth2's scaled disparities)."""
    device = resolve_device(device)
    model, cfg = load_checkpoint_model(checkpoint, device)
    disps, _ = predict_split_disparities(model, cfg, split, device, batch_size, post_process, data_path=data_path)
    return disps


# -------------------------------------------------------------------------------------------- any images
def list_images(source: str | Path) -> list[Path]:
    """An image file, or the image files (``IMAGE_SUFFIXES``) of a folder in name order.

    Raises:
        FileNotFoundError: ``source`` does not exist, or the folder holds no image (the message names it).
        ValueError: two images of the folder share a name stem (their outputs would overwrite each other).
    """
    source = Path(source).expanduser()
    if source.is_file():
        return [source]
    if not source.is_dir():
        raise FileNotFoundError(f"input not found: {source} (expected an image file or a folder of images)")
    images = sorted(p for p in source.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        patterns = ", ".join(f"*{suffix}" for suffix in IMAGE_SUFFIXES)
        raise FileNotFoundError(f"no images ({patterns}) found in {source}")
    stems: dict[str, Path] = {}
    for image in images:
        if image.stem in stems:
            raise ValueError(f"{stems[image.stem].name} and {image.name} in {source} would write the same outputs")
        stems[image.stem] = image
    return images


@torch.no_grad()
def predict_images(
    checkpoint: str | Path,
    source: str | Path,
    out_dir: str | Path,
    device: str | torch.device = "auto",
    batch_size: int = 8,
    progress: bool = True,
) -> list[dict[str, Path]]:
    """Predict depth for image files of any size and write three files per image into ``out_dir``.

    Each image is resized (antialiased bilinear, as the datasets do) to the checkpoint's training resolution;
    the evaluated disparity (:func:`evaluation_disparity`, ``1 / disp_to_depth`` of the network output) is
    resized back to the image's size (bilinear, ``align_corners=False``) and inverted, as the evaluator does,
    so depth is never interpolated.

    * ``<stem>_depth.npy``: (H, W) float32 depth. Monocular models know depth only up to one scale per
      model: the values are in the network's relative units, not metres (multiply by a known scale, e.g. the
      median ratio to LiDAR depth, for metric depth).
    * ``<stem>_disp.png``: the disparity colour map (:func:`colorize_disparity`).
    * ``<stem>_pair.png``: the image and the colour map side by side, (H, 2 W).

    Args:
        checkpoint: checkpoint file or run folder.
        source: image file or folder of images (``IMAGE_SUFFIXES``).
        out_dir: created if needed.
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N``.
        batch_size: images per network pass.
        progress: show a tqdm bar.

    Returns:
        Per image, in input order: ``{"image", "depth", "disp", "pair"}`` paths.

    Raises:
        FileNotFoundError: see :func:`list_images` and :func:`resolve_checkpoint`.
        OSError: an image cannot be decoded (the message names the file).
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be at least 1, got {batch_size}")
    images = list_images(source)
    device = resolve_device(device)
    model, cfg = load_checkpoint_model(checkpoint, device)
    height, width = cfg.data.height, cfg.data.width
    out_dir = Path(out_dir).expanduser()
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[dict[str, Path]] = []
    bar = tqdm(total=len(images), desc="predicting", unit="img", disable=not progress, dynamic_ncols=True)
    for start in range(0, len(images), batch_size):
        paths = images[start : start + batch_size]
        originals = [read_image(path) for path in paths]
        batch = torch.stack([resize_image(image, height, width) for image in originals]).to(device)
        disps = evaluation_disparity(model, batch)
        for path, original, disp in zip(paths, originals, disps):
            size = tuple(original.shape[-2:])
            disp_full = F.interpolate(disp[None].float(), size=size, mode="bilinear", align_corners=False)
            disp_np = disp_full[0, 0].cpu().numpy()
            depth = (1.0 / disp_np).astype(np.float32)
            colour = colorize_disparity(disp_np)
            rgb = (original.permute(1, 2, 0).numpy() * 255.0 + 0.5).clip(0, 255).astype(np.uint8)
            entry = {
                "image": path,
                "depth": out_dir / f"{path.stem}_depth.npy",
                "disp": out_dir / f"{path.stem}_disp.png",
                "pair": out_dir / f"{path.stem}_pair.png",
            }
            np.save(entry["depth"], depth)
            Image.fromarray(colour).save(entry["disp"])
            Image.fromarray(np.concatenate([rgb, colour], axis=1)).save(entry["pair"])
            written.append(entry)
        bar.update(len(paths))
    bar.close()
    return written


# --------------------------------------------------------------------------------------- odometry frames
def _sequence_name(sequence: str | int) -> str:
    try:
        return f"{int(sequence):02d}"
    except ValueError:
        raise ValueError(f"sequence must be a number such as 09, got {sequence!r}") from None


def odometry_frames(data_path: str | Path, sequence: str | int, height: int, width: int) -> KittiOdomDataset:
    """Every frame of ``<data_path>/sequences/<NN>/image_2`` in order, resized to ``height x width``.

    Frames are ``%06d.png`` (or ``.jpg``, monodepth2's converted copies, when there is no PNG) and must be
    numbered ``0 .. N - 1`` without gaps. Items follow ``plgin_train.schema`` (``("color", 0, 0)``), without
    augmentation.

    Raises:
        FileNotFoundError: no image folder or no frames.
        ValueError: frame numbers with gaps.
    """
    name = _sequence_name(sequence)
    folder = Path(data_path).expanduser() / "sequences" / name / "image_2"
    if not folder.is_dir():
        raise FileNotFoundError(f"odometry images not found: {folder}")
    numbered = re.compile(r"^\d{6}$")
    frames: dict[str, list[int]] = {}
    for path in folder.iterdir():
        if path.suffix in (".png", ".jpg") and numbered.match(path.stem):
            frames.setdefault(path.suffix, []).append(int(path.stem))
    suffix = ".png" if ".png" in frames else ".jpg"
    numbers = sorted(frames.get(suffix, []))
    if not numbers:
        raise FileNotFoundError(f"no frames (%06d.png or %06d.jpg) in {folder}")
    if numbers != list(range(len(numbers))):
        missing = sorted(set(range(numbers[-1] + 1)) - set(numbers))
        raise ValueError(f"{folder}: frames must be numbered 0..N-1 without gaps; missing {missing[:5]}")
    return KittiOdomDataset(
        root=str(Path(data_path).expanduser()),
        filenames=[f"{int(name)} {frame} l" for frame in numbers],
        height=height,
        width=width,
        frame_ids=[0],
        scales=[0],
        png=suffix == ".png",
        is_train=False,
    )


def _windows(
    dataset: KittiOdomDataset, length: int, batch_size: int, device: torch.device, progress: bool
) -> Iterator[torch.Tensor]:
    """Every run of ``length`` consecutive frames, in order, in batches: (B, length, 3, H, W).

    Each frame is read once; the last ``length - 1`` frames of a batch are carried into the next.
    """
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0, collate_fn=collate_batch)
    carry: torch.Tensor | None = None
    for batch in tqdm(loader, desc="predicting poses", disable=not progress, dynamic_ncols=True):
        frames = batch[("color", 0, 0)].to(device)
        buffer = frames if carry is None else torch.cat([carry, frames])
        if len(buffer) >= length:
            yield torch.stack([buffer[start : start + length] for start in range(len(buffer) - length + 1)])
        carry = buffer[len(buffer) - (length - 1) :]


def _invert_rigid(transforms: np.ndarray) -> np.ndarray:
    """Exact inverse ``[[R^T, -R^T t], [0, 1]]`` of (..., 4, 4) rigid transforms."""
    rotation_t = np.swapaxes(transforms[..., :3, :3], -1, -2)
    inverse = np.zeros_like(transforms)
    inverse[..., :3, :3] = rotation_t
    inverse[..., :3, 3] = -(rotation_t @ transforms[..., :3, 3:])[..., 0]
    inverse[..., 3, 3] = 1.0
    return inverse


def is_pairwise(model: DepthPoseModel) -> bool:
    """Whether the pose network predicts one frame pair per pass (it has ``predict_pair``)."""
    return callable(getattr(model.pose_net, "predict_pair", None))


def pose_window(model: DepthPoseModel) -> tuple[int, int]:
    """``(a, b)``: a multi-frame network sees frames ``t + a .. t + b`` around target ``t``.

    Raises:
        ValueError: the frame ids are not contiguous (a window would have frames the network never sees).
    """
    ids = sorted(model.frame_ids)
    if ids != list(range(ids[0], ids[-1] + 1)):
        raise ValueError(f"pose evaluation of a multi-frame network needs contiguous frame_ids, got {model.frame_ids}")
    return ids[0], ids[-1]


def _check_length(dataset: KittiOdomDataset, needed: int, what: str) -> None:
    if len(dataset) < needed:
        raise ValueError(f"the sequence has {len(dataset)} frames, fewer than the {needed} that {what} needs")


@torch.no_grad()
def _target_frame_poses(
    model: DepthPoseModel, dataset: KittiOdomDataset, device: torch.device, batch_size: int, progress: bool, what: str
) -> np.ndarray:
    """Multi-frame networks: (C, L, 4, 4) poses of frames ``c + a .. c + b`` in target ``c``'s coordinates,
    for every target ``c = -a .. N - 1 - b`` (the target's own entry, index ``-a``, is the identity).

    Raises:
        ValueError: the sequence is shorter than one window of ``L`` frames (``what`` names the caller's need).
    """
    first, last = pose_window(model)
    offsets = list(range(first, last + 1))
    _check_length(dataset, len(offsets), what)
    pose_net = model.pose_net
    windows = []
    for frames in _windows(dataset, len(offsets), batch_size, device, progress):
        images = [frames[:, k] for k in range(len(offsets))]
        if callable(getattr(pose_net, "predict_snippet", None)):
            stacked = pose_net.predict_snippet(images)  # (B, L - 1, 4, 4) for the sources in temporal order
            to_source = {f: stacked[:, i] for i, f in enumerate(f for f in offsets if f != 0)}
        else:
            outputs = pose_net(dict(zip(offsets, images)), model.frame_ids)
            to_source = {f: outputs[("T", 0, f)] for f in offsets if f != 0}
        identity = torch.eye(4, dtype=images[0].dtype, device=device).expand(len(frames), 4, 4)
        transforms = torch.stack([identity if f == 0 else to_source[f] for f in offsets], dim=1)
        windows.append(_invert_rigid(transforms.double().cpu().numpy()))
    return np.concatenate(windows)


@torch.no_grad()
def model_relative_poses(
    model: DepthPoseModel,
    cfg: Config,
    data_path: str | Path,
    sequence: str | int,
    device: str | torch.device = "cpu",
    batch_size: int = 8,
    progress: bool = True,
) -> np.ndarray:
    """:func:`predict_relative_poses` for a loaded model (see the module docstring for the rule).

    Returns:
        (N - 1, 4, 4) float64, entry ``t`` = pose of frame ``t + 1`` in frame ``t``'s coordinates.
    """
    device = resolve_device(device)
    model.eval()
    dataset = odometry_frames(data_path, sequence, cfg.data.height, cfg.data.width)
    if is_pairwise(model):
        _check_length(dataset, 2, "one frame pair")
        pairs = [
            model.pose_net.predict_pair(frames[:, 0], frames[:, 1]).double().cpu().numpy()
            for frames in _windows(dataset, 2, batch_size, device, progress)
        ]
        return _invert_rigid(np.concatenate(pairs))
    first, last = pose_window(model)
    window_poses = _target_frame_poses(model, dataset, device, batch_size, progress, "the pose network's window")
    n_frames = len(dataset)
    relatives = []
    for t in range(n_frames - 1):
        # The window of target c holds frames t and t + 1 when c + first <= t and t + 1 <= c + last;
        # the target closest to t among those (t itself where possible) supplies the pair.
        target = min(max(t, t + 1 - last, -first), t - first, n_frames - 1 - last)
        poses = window_poses[target + first]
        relatives.append(_invert_rigid(poses[t - target - first]) @ poses[t + 1 - target - first])
    return np.stack(relatives)


@torch.no_grad()
def model_snippet_poses(
    model: DepthPoseModel,
    cfg: Config,
    data_path: str | Path,
    sequence: str | int,
    device: str | torch.device = "cpu",
    snippet_length: int = SNIPPET_LENGTH,
    batch_size: int = 8,
    progress: bool = True,
) -> np.ndarray:
    """:func:`predict_snippet_poses` for a loaded model."""
    if snippet_length < 2:
        raise ValueError(f"snippet_length must be at least 2, got {snippet_length}")
    device = resolve_device(device)
    model.eval()
    if not is_pairwise(model):
        first, last = pose_window(model)
        if last - first + 1 == snippet_length:
            dataset = odometry_frames(data_path, sequence, cfg.data.height, cfg.data.width)
            window_poses = _target_frame_poses(model, dataset, device, batch_size, progress, "one snippet")
            return _invert_rigid(window_poses[:, :1]) @ window_poses
    relatives = model_relative_poses(model, cfg, data_path, sequence, device, batch_size, progress)
    if len(relatives) + 1 < snippet_length:
        raise ValueError(f"the sequence has {len(relatives) + 1} frames, fewer than one snippet of {snippet_length}")
    snippets = []
    for start in range(len(relatives) - snippet_length + 2):
        poses = [np.eye(4)]
        for relative in relatives[start : start + snippet_length - 1]:
            poses.append(poses[-1] @ relative)
        snippets.append(np.stack(poses))
    return np.stack(snippets)


def predict_relative_poses(
    checkpoint: str | Path,
    data_path: str | Path,
    sequence: str | int,
    device: str | torch.device = "cpu",
    **options: Any,
) -> np.ndarray:
    """Relative poses of every consecutive frame pair of a KITTI odometry sequence (module docstring).

    Args:
        checkpoint: checkpoint file or run folder.
        data_path: odometry root (``sequences/NN/image_2``).
        sequence: e.g. ``"09"`` or ``9``.
        device: ``auto``, ``cpu``, ``cuda``...
        options: keyword options of :func:`model_relative_poses`: ``batch_size`` (frames read per batch,
            8) and ``progress`` (show a tqdm bar, True).

    Returns:
        (N - 1, 4, 4) float64 ``inv(P_t) @ P_{t+1}`` estimates, the input of
        :func:`plgin_train.eval.pose.evaluate_pose` (used by ``scripts/evaluate_pose.py --checkpoint``).
    """
    model, cfg = load_checkpoint_model(checkpoint, resolve_device(device))
    return model_relative_poses(model, cfg, data_path, sequence, device, **options)


def predict_snippet_poses(
    checkpoint: str | Path,
    data_path: str | Path,
    sequence: str | int,
    device: str | torch.device = "cpu",
    snippet_length: int = SNIPPET_LENGTH,
    **options: Any,
) -> np.ndarray:
    """Poses of every ``snippet_length``-frame snippet in its first frame's coordinates.

    Snippet ``i`` covers frames ``i .. i + L - 1``; entry ``[i, k]`` is the pose of frame ``i + k`` in frame
    ``i``'s coordinates (``[i, 0]`` is the identity), comparable with ``inv(P_i) @ P_{i+k}``. A multi-frame
    network whose window has ``L`` frames predicts each snippet in one pass (Zhou et al.'s protocol, target in
    the middle for ``frame_ids = [0, -2, -1, 1, 2]``); other networks chain :func:`predict_relative_poses`
    (``Q_{k+1} = Q_k @ rel``), which makes the snippet ATE equal to ``evaluate_pose``'s.

    Args:
        checkpoint, data_path, sequence, device: as for :func:`predict_relative_poses`.
        snippet_length: ``L``, frames per snippet (>= 2).
        options: keyword options of :func:`model_snippet_poses` (``batch_size``, ``progress``).

    Returns:
        (N - L + 1, L, 4, 4) float64.
    """
    model, cfg = load_checkpoint_model(checkpoint, resolve_device(device))
    return model_snippet_poses(model, cfg, data_path, sequence, device, snippet_length, **options)


# ------------------------------------------------------------------------------------------ command line
def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``scripts/predict.py``."""
    parser = argparse.ArgumentParser(
        description="Predict depth for images of any size with a trained checkpoint: writes <name>_depth.npy "
        "(float32, the image's size, relative scale), <name>_disp.png (colour map) and <name>_pair.png."
    )
    parser.add_argument("--checkpoint", required=True, help="run folder (its newest checkpoint) or checkpoint file")
    parser.add_argument("--input", required=True, type=Path, help="image file or folder of .png / .jpg images")
    parser.add_argument("--out", required=True, type=Path, help="output folder (created)")
    parser.add_argument("--device", default="auto", help=DEVICE_CHOICES)
    parser.add_argument("--batch_size", type=int, default=8, help="images per network pass")
    parser.add_argument("--no_progress", action="store_true", help="no progress bar")
    add_debug_flag(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``scripts/predict.py``; input errors exit with one line (``plgin_train.errors``) instead of a traceback."""
    args = build_parser().parse_args(argv)
    with one_line_errors(args.debug):
        device = resolve_device(args.device, option="--device")
        written = predict_images(
            args.checkpoint, args.input, args.out, device, args.batch_size, progress=not args.no_progress
        )
    print(f"wrote depth, colour map and side-by-side image of {len(written)} image(s) to {args.out}")
    print("depth (<name>_depth.npy) is relative: a monocular model knows depth only up to one unknown scale")
    return 0
