"""The trainer: one loop for every model and loss combination.

The step never knows loss names: it asks the model for the union of the losses' ``needs``, sums every
term of every loss (``plgin_train.losses.build``) and logs each as ``<loss>/<term>``.

Determinism and exact resume (CPU): the data order comes from a sampler seeded by ``(train.seed, epoch)``
that can start mid-epoch; each sample's augmentation is drawn from an RNG seeded by
``(train.seed, epoch, index)``, independent of worker processes; model-side randomness (tie-break noise,
WCL grid offsets) uses the global torch RNG, whose state is saved in every checkpoint. So training
2 x 10 steps with a resume in between equals 20 steps straight. Checkpoints hold tensors and plain values
only and load with ``weights_only=True`` (``plgin_train.checkpoint``); ``train.resume=auto`` skips a corrupt
newest checkpoint for the previous readable one, saying so.

Non-finite steps: a step whose loss, sampling grid (``NonFiniteGridError``, raised before ``grid_sample``
where a NaN grid would give finite samples and a crashing backward on the CPU) or gradients are not finite is
skipped and counted, with a message naming the loss term, the warp input or the parameters; after
``train.max_nonfinite_steps`` such steps in a row training stops (``NonFiniteLossError``).

Distributed data parallel: launched by ``torchrun --nproc_per_node=N -m plgin_train --config ...``
(NCCL on CUDA, gloo on CPU). Each process loads ``train.batch_size`` samples per step, so the effective
batch is ``train.batch_size x N``; logging, validation and checkpoints happen on rank 0 only. The DDP wrapper
is made at the first step, with ``find_unused_parameters`` only when a dry step finds parameters that get no
gradient (``unused_parameters``).

Mixed precision (``train.amp``): the networks run under autocast, the losses in float32 with autocast off
(``compute_loss_terms``). Host syncs: on an accelerator a step reads one value on the host, the skip decision
(``train_step``); logging steps read the logged values. monodepth2's colour jitter runs on the training device
(``add_color_aug``), drawn per sample in the workers.
"""

from __future__ import annotations

import json
import os
import random
import time
from collections.abc import Iterator
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, Dataset, Sampler
from tqdm import tqdm

from plgin_train.checkpoint import (
    CHECKPOINT_FOLDER,
    CheckpointError,
    capture_rng_state,
    checkpoint_name,
    read_checkpoint,
    remove_stale_temporaries,
    restore_rng_state,
    run_checkpoints,
    write_checkpoint,
)
from plgin_train.config import Config, config_to_dict, save_config
from plgin_train.data import augment
from plgin_train.data.build import build_dataset, collate_batch, ensure_synthetic
from plgin_train.data.check import check_config
from plgin_train.device import resolve_device
from plgin_train.errors import ReportedError
from plgin_train.geometry.camera import NonFiniteGridError
from plgin_train.losses import Loss, build_loss
from plgin_train.model import DepthPoseModel, build_model
from plgin_train.networks.monodepth2 import count_parameters
from plgin_train.registry import ConfigError
from plgin_train.visualize import add_training_images


# ------------------------------------------------------------------------------------------------ helpers
def mix_seed(*values: int) -> int:
    """A 63-bit seed from integers (stable across processes and runs)."""
    seed = 0x9E3779B97F4A7C15
    for value in values:
        seed = (seed ^ (int(value) + 0x9E3779B97F4A7C15 + (seed << 6) + (seed >> 2))) & ((1 << 63) - 1)
    return seed


#: Share of a batch's depths on one bound of the network's range at which training warns (saturated output).
SATURATED_FRACTION = 0.99


#: Tag of the per-batch scale-crop stream, so that its seed differs from every item seed of the same epoch.
_BATCH_CROP_STREAM = 0x5CA1EC0


class SeededAugmentation(Dataset):
    """Wraps a dataset so that item ``i`` of epoch ``e`` is drawn with RNGs seeded by ``(seed, e, i)``.

    Keys are ``(epoch, index, batch)`` triples (what ``ResumableSampler`` yields), so the epoch reaches
    persistent worker processes too; ``(epoch, index)`` or a plain index (epoch 0) have no batch. The global
    torch / numpy / ``random`` states are restored afterwards, so with ``num_workers=0`` the main process's RNG
    stream is not disturbed by data loading.

    With ``crop_per_batch`` (``data.scale_crop_draw: batch``, Zhou et al.'s one draw per batch) and a key that
    names its batch, the scale-crop of the item is redrawn from a generator seeded by ``(seed, e, batch)``, so
    every item of a batch shares it, whichever worker loads it; its other draws (flip, colour) stay per item.
    This needs a dataset with ``sample_augmentation()``, ``load_item(index, augmentation)`` and ``scale_crop``
    (the KITTI datasets); others are read as ``dataset[index]``.
    """

    def __init__(self, dataset: Dataset, seed: int, crop_per_batch: bool = False):
        self.dataset = dataset
        self.seed = seed
        self.crop_per_batch = crop_per_batch

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def _load(self, epoch: int, index: int, batch: int | None) -> dict:
        dataset: Any = self.dataset
        if not (self.crop_per_batch and batch is not None and getattr(dataset, "scale_crop", 0) > 0):
            return dataset[index]
        augmentation = dataset.sample_augmentation()
        generator = torch.Generator().manual_seed(mix_seed(self.seed, epoch, batch, _BATCH_CROP_STREAM))
        return dataset.load_item(index, augment.redraw_scale_crop(augmentation, dataset.scale_crop, generator))

    def __getitem__(self, key: tuple[int, ...] | int) -> dict:
        epoch, index, batch = (*key, None)[:3] if isinstance(key, tuple) else (0, key, None)
        item_seed = mix_seed(self.seed, epoch, index)
        np_state, py_state = np.random.get_state(), random.getstate()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(item_seed)
            np.random.seed(item_seed % (2**32))
            random.seed(item_seed)
            try:
                return self._load(epoch, index, batch)
            finally:
                np.random.set_state(np_state)
                random.setstate(py_state)


class ResumableSampler(Sampler[tuple[int, int, int]]):
    """Shuffled (or ordered) ``(epoch, index, batch)`` keys for one epoch, split across ranks, starting at any
    batch. ``batch`` numbers the process's batches within the epoch across ranks (``b * world_size + rank`` for
    its b-th batch, counted from the epoch's start, so a resumed epoch numbers its batches as the original run).

    Args:
        size: dataset length.
        batch_size: per-process batch size (only complete batches are produced: drop-last).
        seed: base seed; the permutation of epoch ``e`` is seeded by ``(seed, e)``.
        rank, world_size: the process's share of the permutation (interleaved, DistributedSampler-style).
        shuffle: False keeps the file order.
    """

    def __init__(self, size: int, batch_size: int, seed: int, rank: int = 0, world_size: int = 1, shuffle: bool = True):
        self.size, self.batch_size, self.seed = size, batch_size, seed
        self.rank, self.world_size, self.shuffle = rank, world_size, shuffle
        self.epoch, self.start_batch = 0, 0

    def batches_per_epoch(self) -> int:
        return (self.size // self.world_size) // self.batch_size

    def set_epoch(self, epoch: int, start_batch: int = 0) -> None:
        self.epoch, self.start_batch = epoch, start_batch

    def __iter__(self) -> Iterator[tuple[int, int, int]]:
        if self.shuffle:
            generator = torch.Generator().manual_seed(mix_seed(self.seed, self.epoch))
            order = torch.randperm(self.size, generator=generator).tolist()
        else:
            order = list(range(self.size))
        mine = order[self.rank : self.batches_per_epoch() * self.batch_size * self.world_size : self.world_size]
        start = self.start_batch * self.batch_size
        return iter(
            [
                (self.epoch, index, (position // self.batch_size) * self.world_size + self.rank)
                for position, index in enumerate(mine[start:], start)
            ]
        )

    def __len__(self) -> int:
        return (self.batches_per_epoch() - self.start_batch) * self.batch_size


def loss_labels(entries: list[dict]) -> list[str]:
    """The label of each loss entry in logs and terms: its name, with ``_<k>`` for the k-th of a repeated name."""
    names = [entry["name"] for entry in entries]
    return [name if names.count(name) == 1 else f"{name}_{names[:i].count(name)}" for i, name in enumerate(names)]


def float32_outputs(outputs: dict) -> dict:
    """``outputs`` with every half-precision (bfloat16 / float16) tensor cast to float32 (a differentiable cast)."""
    return {
        k: (v.float() if torch.is_tensor(v) and v.dtype in (torch.float16, torch.bfloat16) else v)
        for k, v in outputs.items()
    }


def compute_loss_terms(
    losses: list[Loss], labels: list[str], batch: dict, outputs: dict
) -> tuple[torch.Tensor, dict[str, torch.Tensor], dict]:
    """Every term of every loss and their sum, computed in float32 whatever autocast state the caller is in.

    Mixed precision (``train.amp``) covers the networks only: their outputs are cast to float32 here and the
    losses run with autocast disabled, so the warp, SSIM, smoothness, the consistency losses and Sinkhorn give
    the numbers of a float32 run on the same network outputs.

    Returns:
        (total, {"<label>/<term>": value}, {"_aux": tensors for images}).

    Raises:
        NonFiniteGridError: a loss met a non-finite sampling grid; the message starts with the loss label.
    """
    outputs = float32_outputs(outputs)
    terms: dict[str, torch.Tensor] = {}
    aux: dict[str, torch.Tensor] = {}
    device = next((v.device.type for v in outputs.values() if torch.is_tensor(v)), "cpu")
    with torch.autocast(device_type=device, enabled=False):
        for label, loss in zip(labels, losses):
            try:
                values = loss(batch, outputs)
            except NonFiniteGridError as error:
                raise NonFiniteGridError(f"{label}: {error}") from None
            for key, value in values.items():
                if key.startswith("_"):
                    aux[key] = value
                else:
                    terms[f"{label}/{key}"] = value
        total = torch.stack([v.float() for v in terms.values()]).sum()
    return total, terms, aux


def unused_parameters(model: nn.Module, compute_losses, batch: dict, needs: set[str]) -> list[str]:
    """Names of the trainable parameters that get no gradient from the losses on ``batch`` (a dry step).

    The forward runs in eval mode (batch-norm statistics untouched) with the RNG states restored afterwards,
    and every gradient is cleared again, so training is not changed by the check. A step that fails (a
    non-finite grid) counts every parameter as possibly unused.
    """
    was_training = model.training
    model.eval()
    try:
        with torch.random.fork_rng(devices=[batch_device(batch)] if batch_device(batch).type == "cuda" else []):
            try:
                total, _, _ = compute_losses(batch, model(batch, needs))
            except NonFiniteGridError:
                return [name for name, p in model.named_parameters() if p.requires_grad]
            total.backward()
        return [name for name, p in model.named_parameters() if p.requires_grad and p.grad is None]
    finally:
        model.zero_grad(set_to_none=True)
        model.train(was_training)


def batch_device(batch: dict) -> torch.device:
    return next((v.device for v in batch.values() if torch.is_tensor(v)), torch.device("cpu"))


def add_pyramid(batch: dict, frame_ids, scales) -> dict:
    """Make the missing ``("color", f, s)`` of a batch from scale 0 (in place; returns it): the dataset's resize
    (``augment.resize_image``, antialiased bilinear from scale 0), batched over samples and frames on the
    batch's device. Scale 0 is already flipped and cropped, and the resize commutes with a flip."""
    frame_ids = list(frame_ids)
    missing = [s for s in scales if s != 0 and ("color", frame_ids[0], s) not in batch]
    if not missing or ("color", frame_ids[0], 0) not in batch:
        return batch
    frames = torch.cat([batch[("color", f, 0)] for f in frame_ids])  # (N B, 3, H, W)
    height, width = frames.shape[-2:]
    for s in missing:
        for f, image in zip(frame_ids, augment.resize_image(frames, height >> s, width >> s).chunk(len(frame_ids))):
            batch[("color", f, s)] = image
    return batch


def add_color_aug(batch: dict, frame_ids) -> dict:
    """Make ``("color_aug", f, 0)`` of a batch whose items carry a deferred jitter draw (in place; returns it).

    The frames of a sample share its draw (``augment.jitter_color_aug``); a batch without the draw's keys, or
    that already has ``color_aug``, is left as it is.
    """
    frame_ids = list(frame_ids)
    if augment.JITTER_FACTORS not in batch or ("color_aug", frame_ids[0], 0) in batch:
        return batch
    frames = torch.stack([batch[("color", f, 0)] for f in frame_ids], dim=1)  # (B, N, 3, H, W)
    jittered = augment.jitter_color_aug(
        frames, batch[augment.JITTER_FACTORS], batch[augment.JITTER_ORDER], batch[augment.JITTER_APPLIED]
    )
    for i, f in enumerate(frame_ids):
        batch[("color_aug", f, 0)] = jittered[:, i]
    return batch


def clip_gradients(parameters: Iterator[nn.Parameter], max_norm: float, mode: str) -> torch.Tensor:
    """Clip the gradients in place and return their global norm before clipping (non-finite if any is).

    ``global``: ``torch.nn.utils.clip_grad_norm_`` (all gradients scaled by ``max_norm / (norm + 1e-6)`` when
    the global norm exceeds ``max_norm``). ``per_parameter``: slim's ``clip_gradient_norm`` (TF's
    ``clip_by_norm`` per variable): each tensor ``g`` becomes ``g max_norm / max(|g|, max_norm)``, Gordon et al.'s
    ``create_train_op(clip_gradient_norm=10.0)``. No host synchronisation in either mode.
    """
    params = [p for p in parameters if p.grad is not None]
    if mode == "global":
        return torch.nn.utils.clip_grad_norm_(params, max_norm)
    if not params:
        return torch.zeros(())
    norms = torch.stack([p.grad.detach().norm() for p in params])
    if max_norm != float("inf"):
        scales = max_norm / torch.clamp(norms, min=max_norm)
        for p, scale in zip(params, scales):
            p.grad.detach().mul_(scale.to(p.grad.dtype))
    return norms.norm()


def to_device(batch: dict, device: torch.device) -> dict:
    """Move a batch's tensors, and the per-image tensor lists (``collate_batch``), to ``device``."""

    def move(value: Any) -> Any:
        if torch.is_tensor(value):
            return value.to(device, non_blocking=True)
        if isinstance(value, list):
            return [move(v) for v in value]
        return value

    return {key: move(value) for key, value in batch.items()}


class NonFiniteLossError(ReportedError, RuntimeError):
    """Training stopped after too many consecutive non-finite steps."""


# ------------------------------------------------------------------------------------------------ trainer
@dataclass(frozen=True)
class TrainStep:
    """What :meth:`Trainer.train_step` did.

    Attributes:
        applied: the optimiser stepped (False: a non-finite step, skipped without changing any state).
        loss: the total loss, detached (NaN when a non-finite sampling grid ended the step before the losses).
        terms: ``{"<loss>/<term>": value}`` of every loss term (empty after a grid error).
        outputs: the model's outputs, float32 (empty after a grid error).
        aux: the losses' ``_``-prefixed tensors for images (empty after a grid error).
        problem: what was not finite in a skipped step (the loss terms, the warp input behind a sampling grid,
            or the parameters whose gradients went bad); "" for an applied step.
    """

    applied: bool
    loss: torch.Tensor
    terms: dict[str, torch.Tensor]
    outputs: dict
    aux: dict
    problem: str = ""


def compile_networks(model: DepthPoseModel) -> None:
    """``train.compile``: ``torch.compile`` the depth and pose networks in place (``nn.Module.compile``, so the
    state_dict keys and checkpoints are those of the eager model). Compilation happens at the first call; where it
    fails (no working C++ compiler, an unsupported operator) that network runs eagerly and torch logs one warning
    (``torch._dynamo.config.suppress_errors``). Off by default: compiling monodepth2 takes minutes, and on the
    CPU the compiled step is no faster than the eager one (``scripts/bench_train.py`` measures both)."""
    import torch._dynamo

    torch._dynamo.config.suppress_errors = True
    model.depth_net.compile()
    model.pose_net.compile()


class Trainer:
    """Builds data, model, losses and optimiser from a validated ``Config`` and runs training.

    Hook points: ``build_optimizer`` / ``build_scheduler``, ``train_step`` (one optimiser step, a
    :class:`TrainStep`), ``validate``, ``save_checkpoint`` / ``load_checkpoint``, ``evaluate_test``.
    """

    def __init__(self, cfg: Config, progress: bool = True):
        self.cfg = cfg
        self.progress = progress
        self.world_size = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.device = resolve_device(cfg.train.device, self.local_rank, "train.device")
        self.distributed = self.world_size > 1
        if self.distributed and not dist.is_initialized():
            if self.device.type == "cuda":
                dist.init_process_group("nccl", device_id=self.device)  # binds the process to its GPU up front
            else:
                dist.init_process_group("gloo")
        self.is_main = self.rank == 0
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)
            torch.backends.cudnn.benchmark = True

        torch.manual_seed(cfg.train.seed)
        np.random.seed(cfg.train.seed % (2**32))
        random.seed(cfg.train.seed)

        self.out_dir = Path(cfg.output.dir).expanduser()
        if self.is_main:
            ensure_synthetic(cfg.data, progress=progress)
        if self.distributed:
            dist.barrier()
        # every missing or unreadable file of the splits, reported at once (DataCheckError), before any work
        check_config(cfg)

        self.model: DepthPoseModel = build_model(cfg).to(self.device)
        if cfg.train.compile:
            compile_networks(self.model)
        self.losses: list[Loss] = [
            build_loss(entry, f"losses.{i}", frame_ids=cfg.data.frame_ids).to(self.device)
            for i, entry in enumerate(cfg.losses)
        ]
        self.loss_names = loss_labels(cfg.losses)
        self.needs = set().union(*(loss.needs for loss in self.losses))
        # Under DDP the wrapper is made at the first step (``_wrap_ddp``), which checks for unused parameters.
        self.net: nn.Module = self.model
        self.find_unused_parameters: bool | None = None

        self.train_set = SeededAugmentation(
            build_dataset(cfg.data, "train", is_train=True), cfg.train.seed, cfg.data.scale_crop_draw == "batch"
        )
        # monodepth2's colour jitter runs batched on the training device (add_color_aug); the workers only draw it.
        # So do the coarser pyramid scales (add_pyramid): the workers read, resize to scale 0, flip and crop.
        if getattr(self.train_set.dataset, "can_defer_color_jitter", False):
            self.train_set.dataset.defer_color_jitter = True
        self.pyramid_scales: tuple[int, ...] = ()
        if hasattr(self.train_set.dataset, "defer_pyramid") and 0 in self.train_set.dataset.scales:
            self.train_set.dataset.defer_pyramid = True
            self.pyramid_scales = tuple(self.train_set.dataset.scales)
        self.sampler = ResumableSampler(
            len(self.train_set), cfg.train.batch_size, cfg.train.seed, self.rank, self.world_size
        )
        if self.sampler.batches_per_epoch() == 0:
            raise ValueError(
                f"the train split has {len(self.train_set)} samples, fewer than one batch of "
                f"train.batch_size={cfg.train.batch_size} per process"
            )
        self.val_set = self._build_val_set()
        self.train_loader = self._loader(self.train_set, self.sampler, cfg.train.batch_size, persistent=True)

        self.optimizer = self.build_optimizer([p for p in self.model.parameters() if p.requires_grad])
        self.scheduler = self.build_scheduler(self.optimizer)
        # Mixed precision: the networks under autocast, the losses in float32 (compute_loss_terms). bf16 runs on
        # CUDA and on the CPU (torch's CPU autocast); fp16 needs CUDA, for its GradScaler and half kernels.
        self.amp_dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(cfg.train.amp)
        if self.amp_dtype == torch.float16 and self.device.type != "cuda":
            raise ConfigError(
                f"'train.amp': fp16 needs a CUDA device (train.device is {self.device}); use train.amp=bf16 on the CPU"
            )
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp_dtype == torch.float16)

        self.step = 0
        self.epoch = 0
        self.batch_in_epoch = 0
        self.nonfinite_total = 0
        self.saturation_warned: set[str] = set()  # depth bounds already warned about (_depth_at_bounds)
        self.nonfinite_run = 0
        self.writer = None
        self.history: list[dict] = []

    # -------------------------------------------------------------------------------------------- setup
    def build_optimizer(self, parameters: list[nn.Parameter]) -> torch.optim.Optimizer:
        """The optimiser of the trainable ``parameters``: Adam with ``train.lr``, ``train.betas`` and
        ``train.weight_decay``. A subclass may return another optimiser; its ``state_dict`` is checkpointed."""
        train = self.cfg.train
        return torch.optim.Adam(parameters, lr=train.lr, betas=tuple(train.betas), weight_decay=train.weight_decay)

    def build_scheduler(self, optimizer: torch.optim.Optimizer) -> torch.optim.lr_scheduler.LRScheduler:
        """The learning-rate schedule, stepped once after each epoch: StepLR by ``train.scheduler_gamma`` every
        ``train.scheduler_step`` epochs (0: constant). A subclass may return another scheduler."""
        train = self.cfg.train
        step_size = train.scheduler_step if train.scheduler_step > 0 else 10**9
        return torch.optim.lr_scheduler.StepLR(optimizer, step_size, train.scheduler_gamma)

    def _build_val_set(self) -> Dataset | None:
        try:
            dataset = build_dataset(self.cfg.data, "val", is_train=False, load_depth=False)
        except FileNotFoundError as error:
            if "split file not found" in str(error):
                return None
            raise
        if self.cfg.data.dataset == "kitti_raw":
            try:
                return build_dataset(self.cfg.data, "val", is_train=False, load_depth=True)
            except FileNotFoundError:
                return dataset  # no Velodyne scans: validation loss only
        return dataset

    def describe(self) -> str:
        depth = count_parameters(self.model.depth_net)
        pose = count_parameters(self.model.pose_net)
        lines = [
            f"device {self.device} | world size {self.world_size} | effective batch "
            f"{self.cfg.train.batch_size * self.world_size}",
            f"depth network {self.cfg.model.depth['name']}: {depth:,} parameters | pose network "
            f"{self.cfg.model.pose['name']}: {pose:,} parameters",
            f"losses: {', '.join(self.loss_names)} | model computes: "
            f"{', '.join(sorted(self.needs)) or 'target depth + poses'}",
            f"train samples {len(self.train_set)} ({self.sampler.batches_per_epoch()} steps/epoch) | "
            f"val samples {len(self.val_set) if self.val_set is not None else 0}",
        ]
        return "\n".join(lines)

    def _loader(
        self, dataset: Dataset, sampler: Sampler | None, batch_size: int, persistent: bool = False
    ) -> DataLoader:
        """A loader; ``persistent`` keeps the workers across epochs (the sampler carries the epoch)."""
        return DataLoader(
            dataset,
            batch_size=batch_size,
            sampler=sampler,
            shuffle=False,
            num_workers=self.cfg.train.num_workers,
            pin_memory=self.device.type == "cuda",
            drop_last=sampler is not None,
            persistent_workers=persistent and self.cfg.train.num_workers > 0,
            collate_fn=collate_batch,
            # An explicit generator keeps worker seeding from consuming the global RNG (exact resume);
            # augmentation does not depend on worker seeds (SeededAugmentation).
            generator=torch.Generator().manual_seed(self.cfg.train.seed),
        )

    # ------------------------------------------------------------------------------------------- losses
    def compute_losses(self, batch: dict, outputs: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor], dict]:
        """Sum every loss term, in float32 (``compute_loss_terms``). Returns (total, {"loss/term": value},
        {"_aux": tensors for images}).

        Raises:
            NonFiniteGridError: a loss met a non-finite sampling grid; the message starts with the loss label.
        """
        return compute_loss_terms(self.losses, self.loss_names, batch, outputs)

    def train_step(self, batch: dict) -> TrainStep:
        """One optimiser step; a non-finite step is skipped (no parameter or optimiser state changes).

        Host syncs: on an accelerator the step reads one value on the host, the skip decision (loss and gradient
        norm finite, agreed between processes on the device); everything else stays queued on the device. The
        diagnosis of a skipped step reads more (it is rare), and the logging steps read the logged values
        (``train``). On the CPU a non-finite sampling grid raises before backward (``check_grid``) and, under
        DDP, the processes agree on it before backward.

        Returns:
            A :class:`TrainStep`.
        """
        self.prepare_batch(batch)
        if self.distributed and self.net is self.model:
            self._wrap_ddp(batch)
        self.net.train()
        autocast = (
            torch.autocast(device_type=self.device.type, dtype=self.amp_dtype)
            if self.amp_dtype is not None
            else nullcontext()
        )
        problem = ""
        try:
            with autocast:
                outputs = self.net(batch, self.needs)
            outputs = float32_outputs(outputs)
            total, terms, aux = self.compute_losses(batch, outputs)
        except NonFiniteGridError as error:
            # Backward through grid_sample with a non-finite grid can crash the process (CPU), so the step
            # ends here, before any backward.
            outputs, terms, aux = {}, {}, {}
            total = torch.tensor(float("nan"), device=self.device)
            problem = str(error)
        self.optimizer.zero_grad(set_to_none=True)
        has_graph = not problem
        if self.distributed and self.device.type == "cpu":
            # A process whose warp raised has no graph: every process skips backward (DDP reduces gradients in
            # backward, so all must run it or none). Only the CPU raises; a host read there costs nothing.
            flag = torch.tensor(float(has_graph))
            dist.all_reduce(flag, op=dist.ReduceOp.MIN)
            has_graph = bool(flag)
        if has_graph:
            # Backward also for a non-finite loss (its gradients are discarded): deciding first would cost a
            # second host sync per step. Under DDP a process's non-finite gradients reach every process.
            self.scaler.scale(total).backward()
            self.scaler.unscale_(self.optimizer)
            params = [p for p in self.model.parameters() if p.grad is not None]
            if self.cfg.train.grad_clip > 0:
                norm = clip_gradients(params, self.cfg.train.grad_clip, self.cfg.train.grad_clip_mode)
            else:
                norm = torch.nn.utils.get_total_norm([p.grad for p in params]) if params else total.new_zeros(())
            finite = (torch.isfinite(total.detach()) & torch.isfinite(norm)).float()
        else:
            finite = torch.zeros((), device=self.device)
        if self.distributed:
            dist.all_reduce(finite, op=dist.ReduceOp.MIN)  # on the device: every process steps or skips together
        applied = bool(finite)  # the step's one host sync
        if applied:
            # The gradients are known to be finite, so the optimiser steps directly; GradScaler.step would read
            # its own inf check on the host a second time.
            self.optimizer.step()
        if has_graph and self.scaler.is_enabled():
            self.scaler.update()  # fp16: the loss scale falls after an overflow, grows after enough clean steps
        if not applied:
            if not problem:
                problem = self._describe_nonfinite(total, terms)
            self.optimizer.zero_grad(set_to_none=True)
        return TrainStep(applied, total.detach(), terms, outputs, aux, problem)

    def prepare_batch(self, batch: dict) -> dict:
        """The device side of the input pipeline, in place: the coarser pyramid scales (``add_pyramid``) and the
        networks' colour-jittered inputs (``add_color_aug``) of a training batch from the workers."""
        add_pyramid(batch, self.cfg.data.frame_ids, self.pyramid_scales)
        return add_color_aug(batch, self.cfg.data.frame_ids)

    def _describe_nonfinite(self, total: torch.Tensor, terms: dict) -> str:
        """Why a step without a grid error was skipped: its loss terms, or its gradients."""
        if not bool(torch.isfinite(total.detach())):
            bad = [key for key, value in terms.items() if not torch.isfinite(value.detach()).all()]
            return f"non-finite loss ({', '.join(bad)})" if bad else "non-finite loss"
        if any(p.grad is not None and not bool(torch.isfinite(p.grad).all()) for p in self.model.parameters()):
            return self._describe_bad_gradients()
        return "non-finite loss or gradients on another process"

    def _wrap_ddp(self, batch: dict) -> None:
        """Wrap the model in DistributedDataParallel, with ``find_unused_parameters`` only where needed.

        That option costs a traversal of the autograd graph per step; it is needed when some parameters get no
        gradient (e.g. decoder heads of scales no loss reads). ``unused_parameters`` finds out on this first
        batch; the processes agree on the answer (any process with unused parameters turns it on for all).
        """
        flag = torch.tensor(
            float(bool(unused_parameters(self.model, self.compute_losses, batch, self.needs))), device=self.device
        )
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        self.find_unused_parameters = bool(flag)
        self.net = nn.parallel.DistributedDataParallel(
            self.model,
            device_ids=[self.device.index] if self.device.type == "cuda" else None,
            find_unused_parameters=self.find_unused_parameters,
        )

    def _describe_bad_gradients(self) -> str:
        """Which parameters have non-finite gradients (after a finite loss), for the skipped-step message."""
        named = [(name, p) for name, p in self.model.named_parameters() if p.grad is not None]
        bad = [name for name, p in named if not torch.isfinite(p.grad).all()]
        shown = ", ".join(bad[:3]) + (", ..." if len(bad) > 3 else "")
        return f"non-finite gradients with a finite loss in {len(bad)} of {len(named)} parameters ({shown})"

    def _handle_nonfinite(self, problem: str) -> None:
        self.nonfinite_total += 1
        self.nonfinite_run += 1
        if self.is_main:
            tqdm.write(
                f"step {self.step}: {problem}; step skipped "
                f"({self.nonfinite_run} in a row, {self.nonfinite_total} in total)"
            )
        if self.nonfinite_run >= self.cfg.train.max_nonfinite_steps:
            raise NonFiniteLossError(
                f"training stopped: {self.nonfinite_run} consecutive non-finite steps at step {self.step}; "
                f"the last: {problem}"
            )

    # --------------------------------------------------------------------------------------------- loop
    def total_steps(self) -> int:
        per_epoch = self.sampler.batches_per_epoch()
        total = per_epoch * self.cfg.train.epochs
        return min(total, self.cfg.train.max_steps) if self.cfg.train.max_steps > 0 else total

    def bounded_by_max_steps(self) -> bool:
        """Whether ``train.max_steps`` ends the run before ``train.epochs`` does."""
        return 0 < self.cfg.train.max_steps < self.sampler.batches_per_epoch() * self.cfg.train.epochs

    def _progress_description(self) -> str:
        if self.bounded_by_max_steps():
            return f"steps (epoch {self.epoch + 1})"
        return f"epoch {self.epoch + 1}/{self.cfg.train.epochs}"

    def progress_bar(self, total_steps: int) -> tqdm:
        """The training progress bar from the current position: over the run's ``total_steps`` optimiser steps
        when ``train.max_steps`` bounds the run (:meth:`bounded_by_max_steps`), else over the current epoch's
        batches. Shown on rank 0 with ``progress`` only."""
        if self.bounded_by_max_steps():
            total, initial, unit = total_steps, self.step, "step"
        else:
            total, initial, unit = self.sampler.batches_per_epoch(), self.batch_in_epoch, "batch"
        return tqdm(
            total=total,
            initial=initial,
            desc=self._progress_description(),
            unit=unit,
            disable=not (self.progress and self.is_main),
            dynamic_ncols=True,
        )

    def train(self) -> dict:
        """Run (or resume) training; returns the last validation metrics (and test metrics if asked)."""
        cfg = self.cfg
        if self.is_main:
            for path in remove_stale_temporaries(self.checkpoint_dir):
                print(f"removed {path}: a checkpoint write interrupted by an earlier run")
        if cfg.train.resume:
            self.load_resume_checkpoint(cfg.train.resume)
        if self.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            save_config(cfg, self.out_dir / "config.yaml")
            print(self.describe(), flush=True)
            if cfg.output.tensorboard:
                from torch.utils.tensorboard import SummaryWriter

                self.writer = SummaryWriter(str(self.out_dir))
        total_steps = self.total_steps()
        last_val: dict = {}
        validated_at = None  # the step of the last validation in this call
        done = self.step >= total_steps
        start_step = self.step
        # One bar over the run's steps when train.max_steps ends it, else one bar per epoch over its batches.
        by_steps = self.bounded_by_max_steps()
        bar = self.progress_bar(total_steps) if by_steps and not done else None
        while not done and self.epoch < cfg.train.epochs:
            self.sampler.set_epoch(self.epoch, self.batch_in_epoch)
            if by_steps:
                bar.set_description(self._progress_description())
            else:
                bar = self.progress_bar(total_steps)
            tick, images = time.perf_counter(), 0
            for batch in self.train_loader:
                batch = to_device(batch, self.device)
                result = self.train_step(batch)
                self.batch_in_epoch += 1
                if not result.applied:
                    self._handle_nonfinite(result.problem)
                    if not by_steps:
                        bar.update(1)  # the epoch bar counts batches, the step bar optimiser steps
                    continue
                self.nonfinite_run = 0
                self.step += 1
                images += cfg.train.batch_size * self.world_size
                elapsed = time.perf_counter() - tick
                rate = images / max(elapsed, 1e-9)
                # Values are read on the host (a sync) at logging steps only.
                if self.is_main and (self.step % cfg.output.log_every == 0 or self.step == 1):
                    bar.set_postfix(loss=f"{float(result.loss):.4f}", img_s=f"{rate:.1f}")
                    self._log_scalars(result.loss, result.terms, rate, self._depth_at_bounds(result.outputs))
                bar.update(1)
                if self.is_main and cfg.output.image_every > 0 and self.step % cfg.output.image_every == 0:
                    self._log_images(batch, result.outputs, result.aux)
                if cfg.val.every > 0 and self.step % cfg.val.every == 0:
                    last_val, validated_at = self.validate(), self.step
                if cfg.output.checkpoint_every > 0 and self.step % cfg.output.checkpoint_every == 0:
                    self.save_checkpoint()
                if self.step >= total_steps:
                    done = True
                    break
            if not by_steps:
                bar.close()
            if self.batch_in_epoch >= self.sampler.batches_per_epoch():
                # StepLR after the epoch's optimiser steps (monodepth2 stepped it first: a drop one epoch early)
                self.scheduler.step()
                self.epoch += 1
                self.batch_in_epoch = 0
                if cfg.val.every == 0:
                    last_val, validated_at = self.validate(), self.step
            self.save_checkpoint()
        if by_steps and bar is not None:
            bar.close()
        if self.step > start_step and validated_at != self.step:
            # a run that stops at train.max_steps between validations is validated at its last step too
            last_val = self.validate()
        results = {"step": self.step, "epoch": self.epoch, "nonfinite_steps": self.nonfinite_total, "val": last_val}
        if cfg.eval.after_training and self.is_main:
            results["test"] = self.evaluate_test()
        if self.is_main:
            (self.out_dir / "metrics.json").write_text(json.dumps(results, indent=2))
            if self.writer is not None:
                self.writer.close()
        if self.distributed:
            dist.barrier()
        return results

    # ------------------------------------------------------------------------------------------ logging
    def _depth_at_bounds(self, outputs: dict) -> dict[str, float]:
        """Fractions of this batch's finest target depths within 1 % of the network's bounds (empty for a network
        without bounds), and a one-time warning when nearly all of them sit on one bound.

        monodepth2's depth is a sigmoid squashed into ``[min_depth, max_depth]``: a map saturated at a bound
        gets almost no gradient there, so it rarely leaves it; median-scaled validation metrics only show it as
        the constant map's score.
        """
        from plgin_train.eval.depth import depth_bounds, depth_range_fractions

        depth = outputs.get(("depth", 0, 0))
        try:
            low, high = depth_bounds(self.model.depth_net)
        except ValueError:
            return {}
        if depth is None:
            return {}
        # the same count as the test-time signal (evaluate_test), on this batch's maps
        fractions = depth_range_fractions(depth.detach().float().cpu().numpy(), low, high)
        for key, bound in (("at_min_depth", low), ("at_max_depth", high)):
            if fractions[key] >= SATURATED_FRACTION and key not in self.saturation_warned:
                self.saturation_warned.add(key)
                name = key.removeprefix("at_")
                tqdm.write(
                    f"warning: step {self.step}: {fractions[key]:.1%} of the predicted depths are at {name} "
                    f"({bound:g}): the depth network has saturated there, where its gradient vanishes, so "
                    f"the run is unlikely to recover; restart with another train.seed or model.depth range"
                )
        return fractions

    def _log_scalars(self, total: torch.Tensor, terms: dict, rate: float, bounds: dict | None = None) -> None:
        values = {k: float(v.detach()) for k, v in terms.items() if not k.startswith("_")}
        lr = self.optimizer.param_groups[0]["lr"]
        text = " | ".join(f"{k} {v:.4g}" for k, v in values.items())
        if bounds:
            text += f" | at min/max depth {bounds['at_min_depth']:.1%}/{bounds['at_max_depth']:.1%}"
        tqdm.write(
            f"step {self.step} | epoch {self.epoch + 1} | loss {float(total):.4f} | {text} | {rate:.1f} img/s "
            f"| lr {lr:.2e}"
        )
        if self.writer is not None:
            for key, value in (bounds or {}).items():
                self.writer.add_scalar(f"train/{key}", value, self.step)
            self.writer.add_scalar("loss/total", float(total), self.step)
            for key, value in values.items():
                self.writer.add_scalar(f"loss/{key}", value, self.step)
            self.writer.add_scalar("train/lr", lr, self.step)
            self.writer.add_scalar("train/images_per_second", rate, self.step)

    def _log_images(self, batch: dict, outputs: dict, aux: dict) -> None:
        if self.writer is not None:
            add_training_images(self.writer, self.step, batch, outputs, aux)

    # ------------------------------------------------------------------------------------------ validation
    @torch.no_grad()
    def validate(self) -> dict:
        """Validation loss terms and, when the split has Velodyne GT, Eigen-style depth metrics (rank 0)."""
        if self.val_set is None or not self.is_main:
            if self.distributed:
                dist.barrier()
            return {}
        from plgin_train.eval.depth import depth_metrics_batch

        self.model.eval()
        batch_size = self.cfg.val.batch_size or self.cfg.train.batch_size
        loader = self._loader(self.val_set, None, batch_size)
        sums: dict[str, float] = {}
        count, n_images = 0, 0
        rng_state = torch.get_rng_state()  # validation must not perturb the training RNG stream
        for i, batch in enumerate(loader):
            if self.cfg.val.max_batches and i >= self.cfg.val.max_batches:
                break
            batch = to_device(batch, self.device)
            outputs = self.model(batch, self.needs)
            try:
                total, terms, _ = self.compute_losses(batch, outputs)
            except NonFiniteGridError as error:
                tqdm.write(f"validation @ step {self.step}: batch {i} skipped: {error}")
                continue
            sums["loss"] = sums.get("loss", 0.0) + float(total)
            for key, value in terms.items():
                if not key.startswith("_"):
                    sums[key] = sums.get(key, 0.0) + float(value)
            count += 1
            if "depth_gt" in batch:
                metrics = depth_metrics_batch(batch["depth_gt"], outputs[("depth", 0, 0)])
                n = int(metrics.pop("n_images"))
                for key, value in metrics.items():
                    sums[f"depth/{key}"] = sums.get(f"depth/{key}", 0.0) + value * n
                n_images += n
        torch.set_rng_state(rng_state)
        results = {k: v / (n_images if k.startswith("depth/") else count) for k, v in sums.items() if count}
        if results:
            text = " | ".join(f"{k} {v:.4f}" for k, v in results.items())
            tqdm.write(f"validation @ step {self.step}: {text}")
            if self.writer is not None:
                for key, value in results.items():
                    self.writer.add_scalar(f"val/{key}", value, self.step)
        self.history.append({"step": self.step, **results})
        if self.distributed:
            dist.barrier()
        return results

    def evaluate_test(self) -> dict:
        """Eigen-protocol depth evaluation of the current model on the split's test_files.txt, next to the
        constant depth map's (``constant_baseline``) and with the scale and depth-bound statistics
        (:func:`plgin_train.eval.depth.evaluate_model_depth`); the statistics also go to TensorBoard ``test/``."""
        from plgin_train.eval.depth import evaluate_model_depth

        split = self.cfg.eval.split or self.cfg.data.split
        metrics = evaluate_model_depth(
            self.model, self.cfg, split, self.device, self.cfg.eval.batch_size, progress=self.progress
        )
        if self.writer is not None:
            for key in ("abs_rel", "rmse", "a1", "median_scale", "scale_std", "at_min_depth", "at_max_depth"):
                if key in metrics:
                    self.writer.add_scalar(f"test/{key}", metrics[key], self.step)
        return metrics

    # ------------------------------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_dir(self) -> Path:
        return self.out_dir / CHECKPOINT_FOLDER

    def state_dict(self) -> dict:
        """Everything exact resume needs, as tensors and plain values (``plgin_train.checkpoint``)."""
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "step": self.step,
            "epoch": self.epoch,
            "batch_in_epoch": self.batch_in_epoch,
            "nonfinite_total": self.nonfinite_total,
            "rng": capture_rng_state(),
            "config": config_to_dict(self.cfg),
        }

    def save_checkpoint(self) -> Path | None:
        """Write ``checkpoints/step_<N>.pt`` atomically (temp file + rename) and keep the last K."""
        if not self.is_main:
            return None
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        path = write_checkpoint(self.state_dict(), self.checkpoint_dir / checkpoint_name(self.step))
        keep = max(1, self.cfg.output.keep_checkpoints)
        for old in run_checkpoints(self.out_dir)[:-keep]:
            old.unlink()
        return path

    def load_resume_checkpoint(self, resume: str) -> Path:
        """Resume from ``train.resume``: ``auto`` (output.dir), a run folder, or a checkpoint file.

        For ``auto`` and run folders the newest readable ``checkpoints/step_*.pt`` is used: an unreadable newer
        one (e.g. damaged on disk) is reported and skipped. A file is used as given.

        Raises:
            FileNotFoundError: nothing to resume from.
            CheckpointError: the file (or every checkpoint of the folder) cannot be read or does not fit.
        """
        target = self.out_dir if resume == "auto" else Path(resume).expanduser()
        if target.is_file():
            self.load_checkpoint(target)
            return target
        found = run_checkpoints(target)[::-1]  # newest first
        if not found:
            raise FileNotFoundError(f"train.resume={resume!r}: no checkpoints/step_*.pt under {target}")
        for path in found:
            try:
                state = read_checkpoint(path, map_location=self.device, required=RESUME_KEYS)
            except CheckpointError as error:
                if self.is_main:
                    print(f"train.resume={resume!r}: {error}; trying the previous checkpoint", flush=True)
                continue
            self.load_state(state, path)
            return path
        raise CheckpointError(
            f"train.resume={resume!r}: none of the {len(found)} checkpoints under {target} is readable"
        )

    def load_checkpoint(self, path: Path) -> None:
        """Restore everything ``state_dict`` saved, so training continues exactly where it stopped.

        Raises:
            CheckpointError: see ``plgin_train.checkpoint.read_checkpoint``, or the file does not fit this model.
        """
        self.load_state(read_checkpoint(path, map_location=self.device, required=RESUME_KEYS), path)

    def load_state(self, state: dict, path: Path) -> None:
        """Apply a checkpoint read from ``path`` (named in messages)."""
        try:
            self.model.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError) as error:
            first = str(error).strip().splitlines()[0]
            raise CheckpointError(f"{path} does not fit this config's model or optimiser: {first}") from None
        self.scheduler.load_state_dict(state["scheduler"])
        self.scaler.load_state_dict(state["scaler"])
        self.step, self.epoch = state["step"], state["epoch"]
        self.batch_in_epoch = state["batch_in_epoch"]
        self.nonfinite_total = state["nonfinite_total"]
        restore_rng_state(state["rng"])
        if self.is_main:
            print(f"resumed from {path} at step {self.step} (epoch {self.epoch + 1}, batch {self.batch_in_epoch})")


#: Keys a checkpoint needs for ``train.resume`` (inference needs only ``model`` and ``config``).
RESUME_KEYS = (
    "model",
    "optimizer",
    "scheduler",
    "scaler",
    "step",
    "epoch",
    "batch_in_epoch",
    "nonfinite_total",
    "rng",
    "config",
)


def train(cfg: Config, progress: bool = True) -> dict[str, Any]:
    """Train a validated config; the function behind ``python -m plgin_train``."""
    trainer = Trainer(cfg, progress=progress)
    try:
        return trainer.train()
    finally:
        if trainer.distributed and dist.is_initialized():
            dist.destroy_process_group()
