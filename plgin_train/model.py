"""The depth + pose model: runs the registered networks and fills the outputs of ``plgin_train.schema``.

The trainer passes the union of the losses' ``needs``; the model computes exactly that, once per step:

* always: ``("disp", 0, s)``, ``("depth", 0, s)`` and ``("T", 0, f)`` for every source ``f``;
* ``DEPTH_ALL_FRAMES``: disparity/depth of every frame id (one depth-network pass over all frames stacked, so a
  depth network with batch norm computes its training statistics over all frames' images: adding a loss that
  needs this changes the target frame's disparity slightly even at weight 0, which a fair "+ loss" ablation
  controls for with the loss at weight 0);
* ``FULL_RES_DEPTH``: ``("depth_full", f, s)``, each scale's disparity bilinearly upsampled to the input size
  before conversion (monodepth2's multi-scale rule);
* ``POSE_BOTH_DIRECTIONS``: ``("T", f, 0)``, by default the exact inverse of ``("T", 0, f)``; with
  ``reverse_pose="network"`` a second pass of a pairwise pose network (``predict_pair(earlier, later)``,
  the transform mapping the first image's camera points into the second's) on the pair in reverse
  temporal order, so each direction is estimated from its own input (the paper, Gordon et al.);
* ``EXPLAINABILITY_MASK``: ``("exp_mask", f, s)`` from a pose network that predicts them.
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from plgin_train import schema
from plgin_train.config import Config
from plgin_train.geometry.pose import invert_transform
from plgin_train.networks import DepthNet, PoseNet, build_network


class DepthPoseModel(nn.Module):
    """A depth network and a pose network behind one ``forward(batch, needs) -> outputs``.

    Args:
        depth_net: a registered ``DepthNet``.
        pose_net: a registered ``PoseNet``.
        frame_ids: frame offsets, target first (``[0, -1, 1]``).
        reverse_pose: ``invert`` or ``network`` (see the module docstring).
    """

    def __init__(self, depth_net: DepthNet, pose_net: PoseNet, frame_ids: Sequence[int], reverse_pose: str = "invert"):
        super().__init__()
        self.depth_net = depth_net
        self.pose_net = pose_net
        self.frame_ids = list(frame_ids)
        self.reverse_pose = reverse_pose
        self.scales = list(depth_net.scales)

    def predict_depth(self, image: torch.Tensor) -> dict[int, torch.Tensor]:
        """Disparities ``{s: (B, 1, H/2^s, W/2^s)}`` of an image batch ``(B, 3, H, W)`` in [0, 1]."""
        return self.depth_net(image)

    def forward(self, batch: dict, needs: Iterable[str] = ()) -> dict[Any, torch.Tensor]:
        needs = set(needs)
        unknown = needs - schema.ALL_NEEDS
        if unknown:
            raise ValueError(f"unknown needs {sorted(unknown)}; known: {sorted(schema.ALL_NEEDS)}")
        outputs: dict[Any, torch.Tensor] = {}
        depth_frames = self.frame_ids if schema.DEPTH_ALL_FRAMES in needs else [0]
        images = torch.cat([batch[("color_aug", f, 0)] for f in depth_frames], dim=0)
        height, width = images.shape[-2:]
        disps = self.depth_net(images)
        for s, disp in disps.items():
            for f, chunk in zip(depth_frames, disp.chunk(len(depth_frames), dim=0)):
                outputs[("disp", f, s)] = chunk
                outputs[("depth", f, s)] = self.depth_net.disp_to_depth(chunk)
                if schema.FULL_RES_DEPTH in needs:
                    upsampled = F.interpolate(chunk, (height, width), mode="bilinear", align_corners=False)
                    outputs[("depth_full", f, s)] = self.depth_net.disp_to_depth(upsampled)

        frames = {f: batch[("color_aug", f, 0)] for f in self.frame_ids}
        outputs.update(self.pose_net(frames, self.frame_ids))
        if schema.POSE_BOTH_DIRECTIONS in needs:
            for f in self.frame_ids[1:]:
                if self.reverse_pose == "invert":
                    outputs[("T", f, 0)] = invert_transform(outputs[("T", 0, f)])
                else:
                    # Second pass on the pair in the opposite order to the one that gave ("T", 0, f): the
                    # forward pass feeds pairs in temporal order, so here the later frame comes first.
                    if f > 0:
                        outputs[("T", f, 0)] = self.pose_net.predict_pair(frames[f], frames[0])
                    else:
                        outputs[("T", f, 0)] = invert_transform(self.pose_net.predict_pair(frames[0], frames[f]))
        if schema.EXPLAINABILITY_MASK in needs and not getattr(self.pose_net, "has_explainability", False):
            raise ValueError(
                "a loss needs explainability masks but the pose network "
                f"'{type(self.pose_net).__name__}' does not predict them (use posexpnet with explainability: true)"
            )
        return outputs


def build_model(cfg: Config) -> DepthPoseModel:
    """Build the model of a validated config (``model.depth``, ``model.pose``, ``model.scales``)."""
    depth_net = build_network(cfg.model.depth, "model.depth", scales=list(cfg.model.scales), frame_ids=cfg.data.frame_ids)
    pose_net = build_network(cfg.model.pose, "model.pose", scales=list(cfg.model.scales), frame_ids=cfg.data.frame_ids)
    if cfg.model.reverse_pose == "network" and not hasattr(pose_net, "predict_pair"):
        raise ValueError(
            f"model.reverse_pose: 'network' needs a pairwise pose network with predict_pair (e.g. resnet_pose), "
            f"not {cfg.model.pose['name']}"
        )
    return DepthPoseModel(depth_net, pose_net, cfg.data.frame_ids, cfg.model.reverse_pose)
