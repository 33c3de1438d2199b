"""The model's reverse pose (``model.reverse_pose``): ``("T", f, 0)`` from the pose network's own pass.

A pose network whose output is a known function of which image sits in which input slot shows that the reverse
transform comes from the re-centred input and is not the inverse of the forward one; the real PoseExpNet shows
the shapes for 3- and 5-frame snippets and that its reverse pass is its forward pass on the re-centred snippet.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pytest
import torch
from torch import Tensor

from plgin_train import schema
from plgin_train.geometry.pose import invert_transform
from plgin_train.model import DepthPoseModel, recentred_snippet
from plgin_train.networks.build import DepthNet, PoseNet
from plgin_train.networks.posexpnet import PoseExpNet

THREE = (0, -1, 1)
FIVE = (0, -2, -1, 1, 2)


class ConstantDepth(DepthNet):
    """Disparity 0.5 everywhere at scale 0 (the depth is irrelevant here)."""

    scales = (0,)

    def forward(self, image: Tensor) -> dict[int, Tensor]:
        return {0: torch.full_like(image[:, :1], 0.5)}

    def disp_to_depth(self, disp: Tensor) -> Tensor:
        return 1.0 / disp


class SlotReadingPose(PoseNet):
    """A snippet pose network with a known output: ``("T", 0, s)`` is the translation
    ``(value of the target image, value of the image in slot s, s)``, no rotation, where an image's value is its
    mean. It records every call."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def forward(self, frames: Mapping[int, Tensor], frame_ids: Sequence[int]) -> dict[tuple[str, int, int], Tensor]:
        self.calls += 1
        outputs = {}
        for s in frame_ids:
            if s == 0:
                continue
            T = torch.eye(4).repeat(frames[0].shape[0], 1, 1)
            T[:, 0, 3] = frames[0].mean(dim=(1, 2, 3))
            T[:, 1, 3] = frames[s].mean(dim=(1, 2, 3))
            T[:, 2, 3] = float(s)
            outputs[("T", 0, s)] = T
        return outputs


def frame_batch(frame_ids: Sequence[int], batch_size: int = 2, size: tuple[int, int] = (8, 16)) -> dict:
    """Images whose value is ``10 + f`` for frame ``f`` (so a slot's value names the frame in it)."""
    return {("color_aug", f, 0): torch.full((batch_size, 3, *size), 10.0 + f) for f in frame_ids}


def test_recentred_snippet_by_hand() -> None:
    """Frame g goes to slot g - target where that slot exists; the rest fill the free slots in increasing order.
    3 frames, target 1: 0 -> slot -1; -1 (offset -2, no slot) -> the free slot 1. Target -1 mirrors it.
    5 frames, target 1: -1 -> -2, 0 -> -1, 2 -> 1, and -2 (offset -3) -> the free slot 2. Target 2: 0 -> -2,
    1 -> -1; -2 and -1 (offsets -4, -3) -> slots 1 and 2. Target -2: -1 -> 1, 0 -> 2; 1 and 2 -> slots -2, -1.
    Asymmetric ids (0, 1, 2), target 1: 2 -> 1; 0 (offset -1, no slot) -> the free slot 2."""
    assert recentred_snippet(THREE, 1) == {0: 1, -1: 0, 1: -1}
    assert recentred_snippet(THREE, -1) == {0: -1, 1: 0, -1: 1}
    assert recentred_snippet(FIVE, 1) == {0: 1, -2: -1, -1: 0, 1: 2, 2: -2}
    assert recentred_snippet(FIVE, 2) == {0: 2, -2: 0, -1: 1, 1: -2, 2: -1}
    assert recentred_snippet(FIVE, -1) == {0: -1, -1: -2, 1: 0, 2: 1, -2: 2}
    assert recentred_snippet(FIVE, -2) == {0: -2, 1: -1, 2: 0, -2: 1, -1: 2}
    assert recentred_snippet((0, 1, 2), 1) == {0: 1, 1: 2, 2: 0}
    with pytest.raises(ValueError, match=r"recentred_snippet: target 0 is not a source id of \[0, -1, 1\]"):
        recentred_snippet(THREE, 0)


@pytest.mark.parametrize("frame_ids", [THREE, FIVE], ids=["3 frames", "5 frames"])
def test_reverse_transform_comes_from_the_recentred_input(frame_ids: tuple[int, ...]) -> None:
    """With reverse_pose "network", ("T", f, 0) is the known network's output for the snippet re-centred on f,
    read at the slot holding frame 0 (slot -f for these symmetric ids): translation (10 + f, 10 + 0, -f), i.e.
    target image f, slot image 0. The inverse of ("T", 0, f) = translation (10, 10 + f, f) would be
    -(10, 10 + f, f), what reverse_pose "invert" returns. One extra pass per source."""
    batch = frame_batch(frame_ids)
    pose_net = SlotReadingPose()
    needs = {schema.POSE_BOTH_DIRECTIONS}
    outputs = DepthPoseModel(ConstantDepth(), pose_net, frame_ids, reverse_pose="network")(batch, needs)
    assert pose_net.calls == len(frame_ids)
    inverted = DepthPoseModel(ConstantDepth(), SlotReadingPose(), frame_ids, reverse_pose="invert")(batch, needs)
    for f in frame_ids[1:]:
        assert outputs[("T", 0, f)][:, :3, 3].tolist() == [[10.0, 10.0 + f, f]] * 2
        reverse = outputs[("T", f, 0)]
        assert reverse.shape == (2, 4, 4)
        assert reverse[:, :3, 3].tolist() == [[10.0 + f, 10.0, -f]] * 2
        assert torch.equal(reverse[:, :3, :3], torch.eye(3).expand(2, 3, 3))
        assert inverted[("T", f, 0)][:, :3, 3].tolist() == [[-10.0, -10.0 - f, -f]] * 2


#: One re-centred snippet per case, written out by hand: (source f, {slot: frame}, slot holding frame 0).
HAND_LAYOUTS = {THREE: (1, {0: 1, -1: 0, 1: -1}, -1), FIVE: (2, {0: 2, -2: 0, -1: 1, 1: -2, 2: -1}, -2)}


@pytest.mark.parametrize("frame_ids", [THREE, FIVE], ids=["3 frames", "5 frames"])
def test_posexpnet_reverse_pass_is_its_forward_on_the_recentred_snippet(frame_ids: tuple[int, ...]) -> None:
    """Real PoseExpNet with explainability, random weights and images (B = 2, 64 x 192): every ("T", f, 0) is
    (B, 4, 4) and equals the forward pass's ("T", 0, slot of frame 0) on the snippet re-centred on f (3 frames,
    f = 1: target I_1, I_0 in slot -1, I_-1 in slot 1; 5 frames, f = 2: I_0 in slot -2, see HAND_LAYOUTS); the
    masks of that forward pass are not needed (predict_motion gives the transforms alone); and it is not the
    inverse of ("T", 0, f)."""
    torch.manual_seed(0)
    net = PoseExpNet(explainability=True, frame_ids=frame_ids)
    images = {f: torch.rand(2, 3, 64, 192) for f in frame_ids}
    batch = {("color_aug", f, 0): image for f, image in images.items()}
    model = DepthPoseModel(ConstantDepth(), net, frame_ids, reverse_pose="network")
    with torch.no_grad():
        outputs = model(batch, {schema.POSE_BOTH_DIRECTIONS})
        source, layout, slot = HAND_LAYOUTS[frame_ids]
        expected = net({s: images[frame] for s, frame in layout.items()}, frame_ids)[("T", 0, slot)]
        torch.testing.assert_close(outputs[("T", source, 0)], expected, rtol=1e-5, atol=1e-7)
        for f in frame_ids[1:]:
            assert outputs[("T", f, 0)].shape == (2, 4, 4)
            assert not torch.allclose(outputs[("T", f, 0)], invert_transform(outputs[("T", 0, f)]), atol=1e-6)
        motion = net.predict_motion(images, frame_ids)
        forward = net(images, frame_ids)
    assert set(motion) == {("T", 0, f) for f in frame_ids[1:]}
    for key, transform in motion.items():
        torch.testing.assert_close(transform, forward[key], rtol=0, atol=0)


def test_reverse_pass_trains_the_pose_network() -> None:
    """The reverse estimate is part of the graph: a loss on ("T", 1, 0) alone reaches PoseExpNet's weights."""
    torch.manual_seed(1)
    net = PoseExpNet(explainability=False, frame_ids=THREE)
    batch = {("color_aug", f, 0): torch.rand(1, 3, 64, 192) for f in THREE}
    outputs = DepthPoseModel(ConstantDepth(), net, THREE, reverse_pose="network")(batch, {schema.POSE_BOTH_DIRECTIONS})
    outputs[("T", 1, 0)][:, :3, 3].sum().backward()
    assert net.pose_pred.weight.grad.abs().sum() > 0
