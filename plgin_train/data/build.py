"""Dataset registry.

A registered dataset is a ``torch.utils.data.Dataset`` whose items follow ``plgin_train.schema``.
Its constructor takes ``root``, ``filenames`` (split lines), ``is_train`` and the ``data.*`` settings
as keyword arguments (see ``KittiRawDataset``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import yaml
from torch.utils.data import Dataset, default_collate

from plgin_train.config import DataConfig
from plgin_train.data.splits import SplitLineError, read_split_lines, resolve_split, split_file
from plgin_train.registry import DATASETS, ConfigError

#: Batch keys whose per-item tensors differ in size between KITTI's dates; they are collated as lists.
PER_IMAGE_KEYS = ("depth_gt",)


def collate_batch(items: list[dict]) -> dict:
    """The DataLoader's ``collate_fn`` for dataset items (``plgin_train.schema``): every key stacked as
    ``default_collate`` does, except ``PER_IMAGE_KEYS``, kept as a list of per-item tensors because their size
    is the original image's, which differs between KITTI's dates (1242x375 on 2011_09_26, 1224x370 on
    2011_09_28, ...) while the network inputs are resized to one training size."""
    if not items:
        return {}
    kept = {key: [item[key] for item in items] for key in PER_IMAGE_KEYS if key in items[0]}
    batch = default_collate([{k: v for k, v in item.items() if k not in kept} for item in items])
    batch.update(kept)
    return batch


def resolve_split_folder(split: str, data_path: str) -> Path:
    """Locate ``data.split``: a folder (relative to the working directory or to ``data.path``) or a name
    under the project's ``splits/`` (see ``plgin_train.data.splits``)."""
    candidate = Path(split).expanduser()
    if candidate.is_dir():
        return candidate
    under_data = Path(data_path).expanduser() / split
    if split and under_data.is_dir():
        return under_data
    return resolve_split(split)


#: Generator settings that ``synthetic.yaml`` files written before they existed were generated with.
SYNTHETIC_LEGACY_DEFAULTS = {"dates": 1, "test_drives": 1, "moving_cars": 0, "exposure": 0.0}


def ensure_synthetic(cfg: DataConfig, progress: bool = True) -> None:
    """Generate the synthetic dataset into ``data.path`` when ``data.synthetic.kind`` is set and it is absent.

    The generator settings are recorded in ``<data.path>/synthetic.yaml``; an existing folder generated
    with other settings is an error (delete it or choose another ``data.path``) rather than silently stale.
    A record without the later keys (``dates``, ``test_drives``, ``moving_cars``, ``exposure``) was written by
    the single-date generator and reads as :data:`SYNTHETIC_LEGACY_DEFAULTS` (one date), so such a folder
    still matches a config asking for ``dates: 1`` and is reported as different data under ``dates: 2``.
    """
    syn = cfg.synthetic
    if not syn.kind:
        return
    root = Path(cfg.path).expanduser()
    wanted = {
        "kind": syn.kind,
        "height": syn.height,
        "width": syn.width,
        "drives": syn.drives,
        "frames": syn.frames,
        "seed": syn.seed,
        "dates": syn.dates,
        "test_drives": syn.test_drives,
        "moving_cars": syn.moving_cars,
        "exposure": float(syn.exposure),
    }
    record = root / "synthetic.yaml"
    if root.exists() and any(root.iterdir()):
        if not record.is_file():
            return  # a user-provided dataset at that path: use it as it is
        found = yaml.safe_load(record.read_text())
        if isinstance(found, dict):
            found = {**SYNTHETIC_LEGACY_DEFAULTS, **found}
        if found != wanted:
            raise ConfigError(
                f"data.path {root} holds synthetic data generated with {found}, but the config asks for {wanted}; "
                "delete the folder or set another data.path"
            )
        return
    from plgin_train.data import synthetic

    print(f"generating synthetic KITTI-format {syn.kind} data into {root} ...", flush=True)
    generate = synthetic.generate_raw if syn.kind == "raw" else synthetic.generate_odom
    count_key = "n_drives" if syn.kind == "raw" else "n_sequences"
    generate(
        root,
        height=syn.height,
        width=syn.width,
        n_frames=syn.frames,
        seed=syn.seed,
        progress=progress,
        n_dates=syn.dates,
        n_test_drives=syn.test_drives,
        moving_cars=syn.moving_cars,
        exposure=float(syn.exposure),
        **{count_key: syn.drives},
    )
    record.write_text(yaml.safe_dump(wanted))


def build_dataset(
    cfg: DataConfig,
    mode: str,
    is_train: bool,
    load_depth: bool = False,
    frame_ids: Sequence[int] | None = None,
    split: str | None = None,
    scales: Sequence[int] = (0, 1, 2, 3),
) -> Dataset:
    """Build the configured dataset for one split file.

    Args:
        cfg: the ``data`` section.
        mode: split file stem: ``train``, ``val``, ``test`` or e.g. ``test_files_09``.
        is_train: enables augmentation.
        load_depth: add Velodyne ``depth_gt`` (raw datasets).
        frame_ids: override ``cfg.frame_ids`` (evaluation only needs the target, ``[0]``).
        split: override ``cfg.split``.
        scales: pyramid scales to produce.

    Raises:
        SplitLineError: a malformed line, named by the split file and its line number.
    """
    folder = resolve_split_folder(split or cfg.split, cfg.path)
    lines = read_split_lines(folder, mode)
    if not lines:
        raise ValueError(f"split file {split_file(folder, mode)} is empty")
    settings = dict(
        root=str(Path(cfg.path).expanduser()),
        filenames=[text for _, text in lines],
        height=cfg.height,
        width=cfg.width,
        frame_ids=list(frame_ids if frame_ids is not None else cfg.frame_ids),
        scales=list(scales),
        png=cfg.png,
        use_resized=cfg.use_resized,
        is_train=is_train,
        color_jitter=cfg.color_jitter,
        jitter_style=cfg.jitter_style,
        flip=cfg.flip,
        scale_crop=cfg.scale_crop,
        load_depth=load_depth,
        depth_source=cfg.gt_depth_source,
        depth_rounding=cfg.gt_rounding,
        intrinsics_convention=cfg.intrinsics_convention,
    )
    try:
        return DATASETS.build(cfg.dataset, settings, where="data.dataset")
    except SplitLineError as error:  # the dataset knows the line's position, this function its file
        if error.index is None:
            raise
        number = lines[error.index][0]
        raise SplitLineError(f"{split_file(folder, mode)} line {number}: {error.reason}", reason=error.reason) from None
