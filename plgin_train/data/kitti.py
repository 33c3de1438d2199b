"""KITTI raw and odometry datasets producing the batch keys of ``plgin_train.schema``.

An item holds, for every frame offset ``f`` in ``frame_ids`` and pyramid scale ``s`` in ``scales``,
``("color", f, s)`` / ``("color_aug", f, s)`` (3, H/2^s, W/2^s), ``("K", s)`` / ``("inv_K", s)`` (4, 4) and
``"index"``; ``kitti_raw`` adds ``"depth_gt"`` (1, H_gt, W_gt) when ``load_depth``; ``kitti_odom`` adds
``("pose_gt", f)`` (4, 4) when ``poses/NN.txt`` exists. See ``plgin_train.schema`` for their meaning.

Processing of one item, in this order:

1. every frame is read (RGB, float32 in [0, 1]);
2. scale 0 is the image resized to ``height x width`` (with ``scale_crop``: resized to the upscaled size
   and cropped, the same crop for all frames), antialiased bilinear from the original image; scale ``s``
   is resized from scale 0 (never chained from scale ``s - 1``);
3. a flip mirrors every image of every frame and scale (``torch.flip`` along the width) and ``depth_gt``;
4. ``color_aug`` is the colour jitter of each ``color`` image with one draw of factors per sample
   (``color_aug`` is ``color`` without jitter); with ``jitter_style`` vid2depth or gordon, whose readers
   augment the one stack that networks and losses share, the frames read in step 1 are augmented instead
   (one draw for all frames), so ``color`` and ``color_aug`` are both the augmented images; when the trainer
   sets ``defer_color_jitter`` (monodepth2's style), the item has no ``color_aug`` but the sample's draw as
   tensors, and the trainer jitters scale 0 batched on its device after the transfer; with ``defer_pyramid``
   (set by the trainer) items hold scale 0 only, and the trainer resizes scales >= 1 from it on its device;
5. K: the calibration's 3x3 part (the baseline column of ``P_rect`` is ignored), taken at the calibration's
   image size and scaled to the training size, shifted by the crop, mirrored on flip, scaled by 1/2^s,
   following ``intrinsics_convention`` (``plgin_train.data.augment``).

Augmentation happens only when ``is_train``; its random draws come from torch's RNG
(``plgin_train.data.augment.sample_augmentation``), and ``load_item`` applies explicit parameters.

Resized cache: when ``<root>/resized/<width>x<height>/prepare.json`` exists and says ``complete`` (written by
``python -m plgin_train.data.prepare --resize <width>x<height>``), images are read from that mirror of the
image folders instead of the full-size files (``use_resized``, default on). Its images were resized with the
same function as step 2, so scale 0 is the same image up to 8-bit rounding (and JPEG, when the cache is
JPEG); with ``scale_crop`` the upscaled crop starts from the cached image, as Zhou et al.'s pipeline does from
its pre-resized frames. Intrinsics still come from the calibration at the original image size.
"""

from __future__ import annotations

import abc
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image

from plgin_train.data import augment
from plgin_train.data.augment import Augmentation, IntrinsicsConvention, JitterStyle
from plgin_train.data.build import DATASETS
from plgin_train.data.calib import (
    DepthSource,
    Rounding,
    raw_projection,
    read_odometry_calib,
    read_odometry_poses,
    velodyne_to_depth_map,
)
from plgin_train.data.splits import SplitLineError, parse_line

Item = dict[Any, torch.Tensor]

_SIDE_TO_CAM = {"l": 2, "r": 3}
#: Folder of the resized caches under a dataset root, one sub-folder ``<width>x<height>`` per size.
RESIZED_DIR = "resized"
#: The cache's manifest: ``{"width", "height", "ext", "complete", "original_sizes": {image folder: [H, W]}}``.
RESIZED_MANIFEST = "prepare.json"


def resized_cache(root: str | Path, height: int, width: int) -> tuple[Path, dict] | None:
    """``(folder, manifest)`` of the complete resized cache of ``root`` at ``height x width``, or None."""
    folder = Path(root) / RESIZED_DIR / f"{width}x{height}"
    try:
        manifest = json.loads((folder / RESIZED_MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return (folder, manifest) if manifest.get("complete") else None


_DEPTH_SOURCES = ("camera_z", "lidar_x")
_ROUNDINGS = ("round", "monodepth2")


def read_image(path: str | Path) -> torch.Tensor:
    """Read an image file as RGB.

    Returns:
        (3, H, W) float32 in [0, 1].

    Raises:
        FileNotFoundError: no file at ``path``.
        OSError: the file cannot be decoded; the message names it.
    """
    try:
        with Image.open(path) as image:
            array = np.array(image.convert("RGB"))
    except FileNotFoundError:
        raise FileNotFoundError(f"image not found: {path}") from None
    except (OSError, ValueError, SyntaxError) as error:  # PIL's decoders raise all three on corrupt data
        raise OSError(f"cannot read image {path}: {error}") from error
    return torch.from_numpy(array).permute(2, 0, 1).float().div_(255.0)


class _DirectoryListing:
    """``os.path.exists`` for many files through one ``os.listdir`` per directory."""

    def __init__(self) -> None:
        self._entries: dict[str, frozenset[str]] = {}

    def exists(self, path: str) -> bool:
        directory, name = os.path.split(path)
        if directory not in self._entries:
            try:
                self._entries[directory] = frozenset(os.listdir(directory))
            except OSError:
                self._entries[directory] = frozenset()
        return name in self._entries[directory]


class _KittiDataset(torch.utils.data.Dataset, abc.ABC):
    """Shared loading, resizing and augmentation of the KITTI raw and odometry datasets.

    Args:
        root: dataset root (raw: holds the date folders; odometry: holds ``sequences/`` and ``poses/``).
        filenames: split lines (``plgin_train.data.splits``).
        height, width: training size, divisible by ``2 ** max(scales)``.
        frame_ids: frame offsets relative to the line's frame; must contain 0.
        scales: pyramid scales.
        png: images are ``.png`` (else ``.jpg``, monodepth2's converted raw data).
        is_train: enable the augmentations below (all off otherwise).
        color_jitter: colour augmentation in ``jitter_style``.
        jitter_style: ``monodepth2`` (p = 0.5, ``color_aug`` only), ``vid2depth`` or ``gordon`` (their
            readers' operations, also applied to ``color``); see ``plgin_train.data.augment``.
        flip: horizontal flip with p = 0.5.
        scale_crop: Zhou et al.'s random scale in [1, 1 + scale_crop] and crop back; 0 disables.
        load_depth: add ``depth_gt`` from the Velodyne scan (raw only).
        depth_source: ``camera_z`` or ``lidar_x`` (``calib.velodyne_to_depth_map``).
        depth_rounding: ``round`` or ``monodepth2`` (``calib.velodyne_to_depth_map``).
        intrinsics_convention: ``monodepth2`` (plain scaling, flip ``cx -> W - cx``) or ``pixel_centre``
            (exact for integer pixel centres, flip ``cx -> W - 1 - cx``); see ``plgin_train.data.augment``.
        use_resized: read the images from the resized cache of ``height x width`` when there is a complete
            one (see the module docstring).
        check_files: at construction, check that every image (every frame id) and scan exists and that the
            calibration files are readable.

    Raises:
        ValueError: a bad argument.
        SplitLineError: a malformed split line (its number among ``filenames`` and its text).
        CalibrationError: a calibration file is missing, unreadable or holds a bad value (file and key).
        FileNotFoundError: ``check_files`` found missing files (how many distinct files and the first few).
    """

    #: Whether ``load_depth`` (Velodyne ``depth_gt``) is available.
    has_depth: bool = False

    def __init__(
        self,
        *,
        root: str,
        filenames: Sequence[str],
        height: int,
        width: int,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
        png: bool = False,
        is_train: bool = False,
        color_jitter: bool = True,
        jitter_style: JitterStyle = "monodepth2",
        flip: bool = True,
        scale_crop: float = 0.0,
        load_depth: bool = False,
        depth_source: DepthSource = "camera_z",
        depth_rounding: Rounding = "round",
        intrinsics_convention: IntrinsicsConvention = "monodepth2",
        use_resized: bool = True,
        check_files: bool = True,
    ) -> None:
        super().__init__()
        self.root = Path(root)
        self.height, self.width = int(height), int(width)
        self.frame_ids = tuple(int(f) for f in frame_ids)
        self.scales = tuple(int(s) for s in scales)
        self.ext = ".png" if png else ".jpg"
        #: Where ``image_path`` points: the root, or the resized cache (then ``original_sizes`` maps each of
        #: its image folders, relative to the root, to the (H, W) of the images it was made from).
        self.image_root = self.root
        self.original_sizes: dict[str, tuple[int, int]] = {}
        cache = resized_cache(self.root, self.height, self.width) if use_resized else None
        if cache is not None:
            self.image_root, self.ext = cache[0], cache[1]["ext"]
            self.original_sizes = {k: (int(v[0]), int(v[1])) for k, v in cache[1]["original_sizes"].items()}
        self.is_train = is_train
        self.color_jitter = color_jitter
        self.jitter_style = jitter_style
        self.flip = flip
        self.scale_crop = float(scale_crop)
        self.load_depth = load_depth
        self.depth_source = depth_source
        self.depth_rounding = depth_rounding
        self.intrinsics_convention = intrinsics_convention
        self._validate_arguments()
        # Calibration and poses read once per date / sequence (per DataLoader worker process).
        self._cache: dict[tuple[Any, ...], Any] = {}
        if not filenames:
            raise ValueError(f"{type(self).__name__}: filenames is empty (no split lines)")
        self.filenames = list(filenames)
        self.samples = [self._parse(line, number) for number, line in enumerate(self.filenames, 1)]
        if check_files:
            self._check_calibration()
            self._check_files()

    # ---------------------------------------------------------------------------------------- layout hooks

    @abc.abstractmethod
    def _parse_folder(self, folder: str, line: str) -> str:
        """Validate the folder field of a split line and return its canonical form."""

    @abc.abstractmethod
    def image_path(self, folder: str, frame: int, side: str) -> str:
        """Path of the image of ``frame`` of camera ``side`` in ``folder``."""

    @abc.abstractmethod
    def intrinsics(self, folder: str, side: str, image_size: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
        """3x3 pixel intrinsics and the ``(height, width)`` they refer to, for an image of ``image_size``."""

    @abc.abstractmethod
    def _check_calibration(self) -> None:
        """Read every calibration file the split needs (their loaders raise errors naming the file)."""

    def _cached(self, key: tuple[Any, ...], load: Callable[[], Any]) -> Any:
        if key not in self._cache:
            self._cache[key] = load()
        return self._cache[key]

    def _extra_paths(self, folder: str, frame: int, side: str) -> list[str]:
        """Files besides the images that an item of this line reads."""
        return []

    def _add_extras(self, item: Item, folder: str, frame: int, side: str, augmentation: Augmentation) -> None:
        """Add dataset-specific keys to ``item``."""

    # -------------------------------------------------------------------------------------------- checks

    def _validate_arguments(self) -> None:
        name = type(self).__name__
        if 0 not in self.frame_ids:
            raise ValueError(f"{name}: frame_ids {list(self.frame_ids)} must contain 0 (the target frame)")
        if len(set(self.frame_ids)) != len(self.frame_ids):
            raise ValueError(f"{name}: frame_ids {list(self.frame_ids)} has duplicates")
        if not self.scales or min(self.scales) < 0 or len(set(self.scales)) != len(self.scales):
            raise ValueError(f"{name}: scales {list(self.scales)} must be distinct non-negative integers")
        factor = 2 ** max(self.scales)
        if self.height <= 0 or self.width <= 0 or self.height % factor or self.width % factor:
            raise ValueError(
                f"{name}: height x width = {self.height} x {self.width} must be positive and divisible by "
                f"2 ** max(scales) = {factor}"
            )
        if self.scale_crop < 0:
            raise ValueError(f"{name}: scale_crop must be >= 0, got {self.scale_crop}")
        if self.depth_source not in _DEPTH_SOURCES:
            raise ValueError(f"{name}: unknown depth_source '{self.depth_source}' (expected {_DEPTH_SOURCES})")
        if self.depth_rounding not in _ROUNDINGS:
            raise ValueError(f"{name}: unknown depth_rounding '{self.depth_rounding}' (expected {_ROUNDINGS})")
        augment.check_convention(self.intrinsics_convention)
        augment.check_jitter_style(self.jitter_style)
        if self.load_depth and not self.has_depth:
            raise ValueError(f"{name}: load_depth=True is not supported (this dataset has no depth_gt)")
        if self.load_depth and self.is_train and self.scale_crop > 0:
            raise ValueError(
                f"{name}: load_depth with scale_crop is not supported: depth_gt stays at the original image size "
                "and cannot follow the crop"
            )

    def _parse(self, line: str, number: int) -> tuple[str, int, str]:
        try:
            folder, frame, side = parse_line(line)
            return self._parse_folder(folder, line), frame, side
        except ValueError as error:
            raise SplitLineError(
                f"{type(self).__name__}: split line {number}: {error}", index=number - 1, reason=str(error)
            ) from None

    def _check_files(self) -> None:
        listing = _DirectoryListing()
        missing: dict[str, None] = {}  # distinct paths in first-seen order: neighbouring lines share frames
        bad_lines = 0
        for folder, frame, side in self.samples:
            paths = [self.image_path(folder, frame + f, side) for f in self.frame_ids]
            paths += self._extra_paths(folder, frame, side)
            absent = [p for p in paths if not listing.exists(p)]
            if absent:
                bad_lines += 1
                missing.update(dict.fromkeys(absent))
        if missing:
            first = list(missing)[:5]
            raise FileNotFoundError(
                f"{bad_lines} of {len(self.samples)} split lines reference missing files ({len(missing)} distinct "
                f"missing files under {self.root}; first: {', '.join(first)})"
            )

    # ----------------------------------------------------------------------------------------------- items

    def __len__(self) -> int:
        return len(self.samples)

    #: Set by the trainer (``can_defer_color_jitter``): items carry monodepth2's jitter draw
    #: (``augment.color_jitter_tensors``) instead of ``color_aug``, which the trainer makes on its device at
    #: scale 0, the only scale the networks read.
    defer_color_jitter = False
    #: Set by the trainer: items carry ``color`` (and ``color_aug``) at scale 0 only; the trainer resizes the
    #: coarser scales from scale 0 on its device (``plgin_train.trainer.add_pyramid``), the same resize.
    defer_pyramid = False

    @property
    def can_defer_color_jitter(self) -> bool:
        """Whether the jitter can move to the training device: monodepth2's style (the network inputs only)."""
        return self.is_train and self.color_jitter and self.jitter_style == "monodepth2"

    def sample_augmentation(self, generator: torch.Generator | None = None) -> Augmentation:
        """Draw one item's augmentation (none unless ``is_train``); see ``augment.sample_augmentation``."""
        if not self.is_train:
            return Augmentation()
        return augment.sample_augmentation(
            self.height,
            self.width,
            flip=self.flip,
            color_jitter=self.color_jitter,
            scale_crop=self.scale_crop,
            jitter_style=self.jitter_style,
            generator=generator,
        )

    def __getitem__(self, index: int) -> Item:
        return self.load_item(index, self.sample_augmentation())

    def load_item(self, index: int, augmentation: Augmentation) -> Item:
        """Build item ``index`` with explicit augmentation parameters (keys: see the module docstring)."""
        crop = augmentation.scale_crop
        if crop and (crop.height, crop.width) != (self.height, self.width):
            raise ValueError(
                f"scale_crop output {crop.height} x {crop.width} differs from the training size "
                f"{self.height} x {self.width}"
            )
        folder, frame, side = self.samples[index]
        originals = {f: read_image(self.image_path(folder, frame + f, side)) for f in self.frame_ids}
        item: Item = {"index": torch.tensor(index, dtype=torch.int64)}
        network_jitter = augmentation.jitter
        if network_jitter is not None and network_jitter.jitters_loss_images:
            # vid2depth's and Gordon et al.'s readers augment the stored frames before any resampling, and
            # networks and losses both read the result.
            stacked = augment.apply_color_jitter(torch.stack([originals[f] for f in self.frame_ids]), network_jitter)
            originals = dict(zip(self.frame_ids, stacked))
            network_jitter = None

        # With defer_pyramid the coarser scales are resized from scale 0 on the training device (Trainer).
        image_scales = (0,) if self.defer_pyramid else self.scales
        for f, image in originals.items():
            if crop:
                full = augment.apply_scale_crop(image, crop)
            else:
                full = augment.resize_image(image, self.height, self.width)
            for s in image_scales:
                scaled = augment.resize_image(full, self.height >> s, self.width >> s)
                item[("color", f, s)] = torch.flip(scaled, dims=(-1,)) if augmentation.flip else scaled

        if self.defer_color_jitter:
            # The trainer jitters scale 0 on its device (augment.jitter_color_aug); the item carries the draw.
            item.update(augment.color_jitter_tensors(network_jitter))
        else:
            for s in image_scales:
                colors = torch.stack([item[("color", f, s)] for f in self.frame_ids])
                jittered = augment.apply_color_jitter(colors, network_jitter) if network_jitter else colors
                for f, image in zip(self.frame_ids, jittered):
                    item[("color_aug", f, s)] = image

        k_calib, (calib_height, calib_width) = self.intrinsics(folder, side, tuple(originals[0].shape[-2:]))
        for s, K in self._pyramid_intrinsics(k_calib, calib_height, calib_width, augmentation).items():
            item[("K", s)] = K.float()
            item[("inv_K", s)] = torch.linalg.inv(K).float()
        self._add_extras(item, folder, frame, side, augmentation)
        return item

    def _pyramid_intrinsics(
        self, k_calib: np.ndarray, calib_height: int, calib_width: int, augmentation: Augmentation
    ) -> dict[int, torch.Tensor]:
        """(4, 4) float64 K per scale from the 3x3 calibration K of an image of ``calib_height x calib_width``."""
        convention = self.intrinsics_convention
        K = torch.eye(4, dtype=torch.float64)
        K[:3, :3] = torch.from_numpy(np.asarray(k_calib, dtype=np.float64))
        crop = augmentation.scale_crop
        if crop:
            K = augment.scale_intrinsics(K, crop.up_width / calib_width, crop.up_height / calib_height, convention)
            K = augment.crop_intrinsics(K, crop.top, crop.left)
        else:
            K = augment.scale_intrinsics(K, self.width / calib_width, self.height / calib_height, convention)
        if augmentation.flip:
            K = augment.flip_intrinsics(K, self.width, convention)
        return {s: augment.scale_intrinsics(K, 2.0**-s, 2.0**-s, convention) for s in self.scales}


@DATASETS.register("kitti_raw")
class KittiRawDataset(_KittiDataset):
    """KITTI raw: ``<root>/<date>/<date>_drive_<NNNN>_sync/image_0{2,3}/data/<frame:010d>.{jpg,png}``.

    Intrinsics are the first three columns of ``P_rect_02`` (``l``) or ``P_rect_03`` (``r``) of
    ``<root>/<date>/calib_cam_to_cam.txt``, at the size ``S_rect_0c`` (read once per date and camera),
    so images stored at another size still get their true intrinsics. ``depth_gt`` (``load_depth``) is the
    scan ``velodyne_points/data/<frame:010d>.bin`` of the target frame projected into that camera at the
    ``S_rect_0c`` size, mirrored with the images on flip. Arguments: see ``_KittiDataset``; items: see
    ``plgin_train.schema``.
    """

    has_depth = True

    def _parse_folder(self, folder: str, line: str) -> str:
        parts = folder.strip("/").split("/")
        if len(parts) != 2:
            raise ValueError(f"malformed kitti_raw split line {line!r}: expected '<date>/<drive>_sync <frame> <l|r>'")
        return "/".join(parts)

    def image_path(self, folder: str, frame: int, side: str) -> str:
        return os.path.join(self.image_root, folder, f"image_0{_SIDE_TO_CAM[side]}", "data", f"{frame:010d}{self.ext}")

    def velodyne_path(self, folder: str, frame: int) -> str:
        """Path of the Velodyne scan of ``frame`` in drive ``folder``."""
        return os.path.join(self.root, folder, "velodyne_points", "data", f"{frame:010d}.bin")

    def _date_dir(self, folder: str) -> Path:
        return self.root / folder.split("/")[0]

    def intrinsics(self, folder: str, side: str, image_size: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
        cam = _SIDE_TO_CAM[side]
        date = folder.split("/")[0]
        p_rect, size = self._cached(("calib", date, cam), lambda: raw_projection(self.root / date, cam))
        return p_rect[:, :3].copy(), size

    def _check_calibration(self) -> None:
        for folder, _, side in self.samples:
            self.intrinsics(folder, side, (0, 0))

    def _extra_paths(self, folder: str, frame: int, side: str) -> list[str]:
        return [self.velodyne_path(folder, frame)] if self.load_depth else []

    def _add_extras(self, item: Item, folder: str, frame: int, side: str, augmentation: Augmentation) -> None:
        if not self.load_depth:
            return
        depth = velodyne_to_depth_map(
            self._date_dir(folder),
            self.velodyne_path(folder, frame),
            cam=_SIDE_TO_CAM[side],
            depth_source=self.depth_source,
            rounding=self.depth_rounding,
        )
        depth_gt = torch.from_numpy(depth)[None]
        item["depth_gt"] = torch.flip(depth_gt, dims=(-1,)) if augmentation.flip else depth_gt


@DATASETS.register("kitti_odom")
class KittiOdomDataset(_KittiDataset):
    """KITTI odometry: ``<root>/sequences/<NN>/image_{2,3}/<frame:06d>.{jpg,png}``.

    Split lines are ``<sequence> <frame> <l|r>`` with the sequence as an integer. Intrinsics are the first
    three columns of ``P2`` (``l``) or ``P3`` (``r``) of ``sequences/<NN>/calib.txt`` at the size of the
    images themselves (the odometry calibration does not state one; for a resized cache, the size of the
    images it was made from). When ``<root>/poses/<NN>.txt`` exists,
    ``("pose_gt", f)`` is the pose of camera 0 at frame ``frame + f`` in camera-0-at-frame-0 coordinates;
    on flip it is mirrored (``augment.mirror_pose``) to stay consistent with the mirrored images.
    ``load_depth`` is not available. Arguments: see ``_KittiDataset``; items: see ``plgin_train.schema``.
    """

    has_depth = False

    def _parse_folder(self, folder: str, line: str) -> str:
        try:
            sequence = int(folder)
        except ValueError:
            raise ValueError(
                f"malformed kitti_odom split line {line!r}: expected '<sequence number> <frame> <l|r>'"
            ) from None
        return f"{sequence:02d}"

    def image_path(self, folder: str, frame: int, side: str) -> str:
        return os.path.join(
            self.image_root, "sequences", folder, f"image_{_SIDE_TO_CAM[side]}", f"{frame:06d}{self.ext}"
        )

    def calib_path(self, folder: str) -> Path:
        """Path of the calibration file of sequence ``folder``."""
        return self.root / "sequences" / folder / "calib.txt"

    def poses_path(self, folder: str) -> Path:
        """Path of the ground-truth poses of sequence ``folder``."""
        return self.root / "poses" / f"{folder}.txt"

    def _sequence_calibration(self, folder: str) -> dict[str, np.ndarray]:
        return self._cached(("calib", folder), lambda: read_odometry_calib(self.calib_path(folder)))

    def intrinsics(self, folder: str, side: str, image_size: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
        projection = self._sequence_calibration(folder)[f"P{_SIDE_TO_CAM[side]}"]
        # the calibration refers to the original images, also when they are read from the resized cache
        size = self.original_sizes.get(f"sequences/{folder}/image_{_SIDE_TO_CAM[side]}", image_size)
        return projection[:, :3].copy(), (int(size[0]), int(size[1]))

    def _check_calibration(self) -> None:
        for folder in {folder for folder, _, _ in self.samples}:
            self._sequence_calibration(folder)

    def _sequence_poses(self, folder: str) -> np.ndarray | None:
        path = self.poses_path(folder)
        return self._cached(("poses", folder), lambda: read_odometry_poses(path) if path.is_file() else None)

    def _add_extras(self, item: Item, folder: str, frame: int, side: str, augmentation: Augmentation) -> None:
        poses = self._sequence_poses(folder)
        if poses is None:
            return
        for f in self.frame_ids:
            if not 0 <= frame + f < len(poses):
                raise IndexError(
                    f"{self.poses_path(folder)} has {len(poses)} poses; frame {frame + f} (line frame {frame}, "
                    f"offset {f}) is out of range"
                )
            pose = torch.from_numpy(poses[frame + f])
            item[("pose_gt", f)] = (augment.mirror_pose(pose) if augmentation.flip else pose).float()
