"""The depth + pose model: runs the registered networks and fills the outputs of ``plgin_train.schema``.

The trainer passes the union of the losses' ``needs``; the model computes exactly that, once per step:

* always: ``("disp", 0, s)``, ``("depth", 0, s)`` and ``("T", 0, f)`` for every source ``f``;
* ``DEPTH_ALL_FRAMES``: disparity/depth of every frame id (one depth-network pass over all frames stacked, so a
  depth network with batch norm computes its training statistics over all frames' images: adding a loss that
  needs this changes the target frame's disparity slightly even at weight 0, which a fair "+ loss" ablation
  controls for with the loss at weight 0);
* ``FULL_RES_DEPTH``: ``("depth_full", f, s)``, each scale's disparity bilinearly upsampled to the input size
  before conversion (monodepth2's multi-scale rule);
* ``POSE_BOTH_DIRECTIONS``: ``("T", f, 0)``, by default the exact inverse of ``("T", 0, f)``
  (``reverse_pose="invert"``); with ``reverse_pose="network"`` estimated by the pose network from its own
  input, as the paper defines WCL ("T_{A->B} and T_{B->A} are estimated from I_A and I_B, respectively") and
  as Gordon et al. run their motion network per direction:

  - a pairwise network (with ``predict_pair(earlier, later)``, the map of the first image's camera points into
    the second's) runs once more on the pair in the order opposite to the forward pass's;
  - a snippet network (target + sources in one pass: posexpnet, posecnn) runs once more per source ``f`` on
    the snippet re-centred on ``f`` (``recentred_snippet``): ``I_f`` is the target view and frame 0 sits in
    the slot of offset ``-f``, whose output is the map of target-camera points into that slot's camera,
    i.e. ``T_{f->0}``. Networks whose forward also predicts something costly the reverse pass does not need
    (posexpnet's explainability masks) offer ``predict_motion(frames, frame_ids)``, the transforms alone;
* ``EXPLAINABILITY_MASK``: ``("exp_mask", f, s)`` from a pose network that predicts them.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from plgin_train import schema
from plgin_train.config import Config
from plgin_train.geometry.pose import invert_transform
from plgin_train.networks import DepthNet, PoseNet, build_network


def recentred_snippet(frame_ids: Sequence[int], target: int) -> dict[int, int]:
    """Which frame feeds each input slot of a snippet pose network when frame ``target`` is its target view.

    A snippet network learns its slot ``s`` from the image at temporal offset ``s`` from the target. With
    ``target`` as the new target view, frame ``g`` goes to slot ``g - target`` wherever that slot exists, so
    every pair the network sees there has the temporal relation it was trained on; in particular frame 0 goes
    to slot ``-target`` (present for the symmetric ids of Zhou's snippets). The frames whose offset has no slot
    (the far end of the snippet) fill the remaining slots, both in increasing order: those slots are outside
    the training distribution whatever their order.

    Args:
        frame_ids: the network's frame ids with 0, e.g. ``(0, -1, 1)`` or ``(0, -2, -1, 1, 2)``.
        target: a source id of ``frame_ids``.

    Returns:
        ``{slot: frame}`` for slot 0 (the target view) and every source slot; e.g. ``(0, -1, 1)``, target 1:
        ``{0: 1, -1: 0, 1: -1}``.
    """
    slots = [f for f in frame_ids if f != 0]
    if target not in slots:
        raise ValueError(f"recentred_snippet: target {target} is not a source id of {list(frame_ids)}")
    layout = {0: target}
    unplaced = []
    for frame in sorted(frame_ids):
        if frame == target:
            continue
        if frame - target in slots:
            layout[frame - target] = frame
        else:
            unplaced.append(frame)
    layout.update(zip(sorted(s for s in slots if s not in layout), unplaced))
    return layout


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

    def _reverse_estimate(self, frames: dict[int, torch.Tensor], f: int) -> torch.Tensor:
        """``("T", f, 0)`` (B, 4, 4) from a pose-network pass of its own (``reverse_pose="network"``)."""
        if hasattr(self.pose_net, "predict_pair"):
            # The pair in the opposite order to the one that gave ("T", 0, f): the forward pass feeds pairs in
            # temporal order, so here the later frame comes first.
            if f > 0:
                return self.pose_net.predict_pair(frames[f], frames[0])
            return invert_transform(self.pose_net.predict_pair(frames[0], frames[f]))
        layout = recentred_snippet(self.frame_ids, f)
        slot_of_target = next(slot for slot, frame in layout.items() if frame == 0)
        predict = getattr(self.pose_net, "predict_motion", self.pose_net)
        transforms = predict({slot: frames[frame] for slot, frame in layout.items()}, self.frame_ids)
        return transforms[("T", 0, slot_of_target)]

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
                    outputs[("T", f, 0)] = self._reverse_estimate(frames, f)
        if schema.EXPLAINABILITY_MASK in needs and not getattr(self.pose_net, "has_explainability", False):
            raise ValueError(
                "a loss needs explainability masks but the pose network "
                f"'{type(self.pose_net).__name__}' does not predict them (use posexpnet with explainability: true)"
            )
        return outputs


def build_model(cfg: Config) -> DepthPoseModel:
    """Build the model of a validated config (``model.depth``, ``model.pose``, ``model.scales``)."""
    depth_net = build_network(
        cfg.model.depth, "model.depth", scales=list(cfg.model.scales), frame_ids=cfg.data.frame_ids
    )
    pose_net = build_network(cfg.model.pose, "model.pose", scales=list(cfg.model.scales), frame_ids=cfg.data.frame_ids)
    return DepthPoseModel(depth_net, pose_net, cfg.data.frame_ids, cfg.model.reverse_pose)
