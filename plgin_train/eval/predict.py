"""Running trained models: load a checkpoint, predict disparities of a split, evaluate depth.

A checkpoint (``checkpoints/step_*.pt`` written by the trainer) stores the resolved config, so the
architecture and the input resolution come from it; a run folder means its newest checkpoint.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from plgin_train.config import Config, config_from_dict
from plgin_train.data.build import build_dataset
from plgin_train.model import DepthPoseModel, build_model


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or a run folder (its newest ``checkpoints/step_*.pt``)."""
    path = Path(path).expanduser()
    if path.is_file():
        return path
    found = sorted((path / "checkpoints").glob("step_*.pt")) if path.is_dir() else []
    if not found:
        raise FileNotFoundError(f"no checkpoint at {path} (expected a .pt file or a run folder with checkpoints/)")
    return found[-1]


def load_checkpoint_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[DepthPoseModel, Config]:
    """Rebuild the model from a checkpoint's saved config and load its weights (eval mode)."""
    file = resolve_checkpoint(path)
    state = torch.load(file, map_location="cpu", weights_only=False)
    if "config" not in state or "model" not in state:
        raise ValueError(f"{file} is not a plgin-train checkpoint (missing 'config' or 'model')")
    cfg = config_from_dict(state["config"])
    for spec in (cfg.model.depth, cfg.model.pose):
        spec.pop("pretrained", None)  # the weights come from the checkpoint, not ImageNet
    model = build_model(cfg)
    model.load_state_dict(state["model"])
    return model.to(device).eval(), cfg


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
    """Disparities (N, h, w) at the model's resolution for the split's test_files.txt, in file order.

    Returns:
        disparities, and the ``depth_gt`` maps of the dataset when ``load_depth`` (else an empty list).
    """
    from plgin_train.eval.depth import post_process_disparity

    data_cfg = cfg.data
    if data_path is not None:
        data_cfg = type(cfg.data)(**{**cfg.data.__dict__, "path": data_path})
    dataset = build_dataset(data_cfg, "test", is_train=False, load_depth=load_depth, frame_ids=[0], split=split, scales=[0])
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0)
    model.eval()
    disps, gts = [], []
    for batch in tqdm(loader, desc="predicting", disable=not progress, dynamic_ncols=True):
        image = batch[("color", 0, 0)].to(device)
        disp = model.predict_depth(image)[0]
        if post_process:
            flipped = model.predict_depth(torch.flip(image, dims=[3]))[0]
            disp = torch.from_numpy(
                np.stack([post_process_disparity(d[0], f[0]) for d, f in zip(disp.cpu().numpy(), flipped.cpu().numpy())])
            )[:, None]
        disps.append(disp[:, 0].float().cpu().numpy())
        if load_depth:
            gts.extend(g[0].numpy() for g in batch["depth_gt"])
    return np.concatenate(disps, axis=0), gts


def evaluate_model_depth(
    model: DepthPoseModel, cfg: Config, split: str, device: torch.device | str, batch_size: int = 8, progress: bool = True
) -> dict:
    """Eigen-protocol metrics of ``model`` on ``split``'s test files, GT projected from Velodyne scans with
    ``data.gt_depth_source`` / ``data.gt_rounding`` (camera_z + round on synthetic data)."""
    from plgin_train.eval.depth import evaluate_depth_maps

    disps, gts = predict_split_disparities(model, cfg, split, device, batch_size, progress=progress, load_depth=True)
    return evaluate_depth_maps(gts, disps)


def predict_disparities(
    checkpoint: str | Path,
    data_path: str,
    split: str,
    device: str = "cpu",
    batch_size: int = 8,
    post_process: bool = False,
) -> np.ndarray:
    """(N, h, w) disparities of a checkpoint on ``split``'s test files (used by scripts/evaluate_depth.py)."""
    model, cfg = load_checkpoint_model(checkpoint, device)
    disps, _ = predict_split_disparities(model, cfg, split, device, batch_size, post_process, data_path=data_path)
    return disps

