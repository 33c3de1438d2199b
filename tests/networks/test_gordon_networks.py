"""Tests of Gordon et al.'s network parts: randomised layer normalisation and the learned-intrinsics head."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
import torchvision
from torch import nn

from plgin_train.networks import build_network
from plgin_train.networks.intrinsics_head import IntrinsicsHead, intrinsics_pyramid
from plgin_train.networks.layer_norm import RandomizedLayerNorm, noise_stddev
from plgin_train.networks.monodepth2 import ResnetDepthNet, ResnetPoseNet
from plgin_train.networks.resnet_encoder import ResnetEncoder

DTYPE = torch.float64


def softplus(x: float) -> float:
    return math.log1p(math.exp(x))


# ------------------------------------------------------------------------------- randomised layer norm
def test_layer_norm_by_hand_without_noise():
    """One channel holding 1, 2, 3, 4: mean 2.5, biased variance 1.25, so y = (x - 2.5) / sqrt(1.25 + 1e-3);
    weight 2 and bias 1 give 2 y + 1. The other sample is normalised with its own statistics (constant 7 -> 0 + 1),
    unlike batch norm. Training mode with stddev 0 is the same."""
    layer = RandomizedLayerNorm(1).double()
    with torch.no_grad():
        layer.weight.fill_(2.0)
        layer.bias.fill_(1.0)
    x = torch.stack([torch.tensor([[1.0, 2.0], [3.0, 4.0]]), torch.full((2, 2), 7.0)])[:, None].to(DTYPE)
    expected_first = 2 * (x[0] - 2.5) / math.sqrt(1.25 + 1e-3) + 1
    for training in (False, True):
        layer.train(training)
        out = layer(x)
        assert torch.allclose(out[0], expected_first, atol=1e-12)
        assert torch.allclose(out[1], torch.ones_like(out[1]), atol=1e-12)


def test_layer_norm_noise_in_training_only_and_truncated():
    """With stddev 0.5 the noise factors 1 + n lie in [1 - 2 x 0.5, 1 + 2 x 0.5] = [0, 2] (truncated at two
    standard deviations); in eval mode there is none."""
    torch.manual_seed(0)
    layer = RandomizedLayerNorm(8)
    layer.stddev = 0.5
    noise = layer._noise(torch.empty(10_000))
    assert noise.abs().max() <= 1.0 and 0.3 < noise.std() < 0.5  # a normal truncated at 2 sigma: std 0.44
    x = torch.randn(4, 8, 5, 5)
    layer.eval()
    reference = layer(x)
    layer.train()
    assert not torch.allclose(layer(x), reference)
    layer.eval()
    assert torch.equal(layer(x), reference)


def test_noise_ramp():
    """0.5 min(step / 10000, 1)^2: 0 at the first step, 0.125 at 5000, 0.5 from 10000 on."""
    assert (
        noise_stddev(0) == 0.0 and noise_stddev(5000) == 0.125 and noise_stddev(10_000) == noise_stddev(50_000) == 0.5
    )


def test_encoder_with_layer_norm_has_no_batch_norm():
    """ResNet18 has 20 batch norms: bn1, two per BasicBlock (8 blocks) and one per downsampling shortcut (3)."""
    encoder = ResnetEncoder(18, norm="randomized_layer")
    assert not any(isinstance(m, nn.BatchNorm2d) for m in encoder.modules())
    assert sum(isinstance(m, RandomizedLayerNorm) for m in encoder.modules()) == 20
    with pytest.raises(ValueError, match="norm must be one of batch, randomized_layer"):
        ResnetEncoder(18, norm="group")


def test_layer_norm_encoder_takes_imagenet_gamma_and_beta(tmp_path: Path):
    """ImageNet batch-norm weights and biases initialise the layer norms' gamma and beta; the running
    statistics, which a layer norm has no use for, are dropped."""
    torch.manual_seed(0)
    state = torchvision.models.resnet18(weights=None).state_dict()
    state["bn1.weight"] = torch.linspace(0.5, 1.5, 64)
    state["layer4.1.bn2.bias"] = torch.linspace(-1.0, 1.0, 512)
    path = tmp_path / "resnet18-f37072fd.pth"
    torch.save(state, path)
    encoder = ResnetEncoder(18, pretrained=str(path), norm="randomized_layer")
    assert torch.equal(encoder.bn1.weight, state["bn1.weight"])
    assert torch.equal(encoder.layer4[1].bn2.bias, state["layer4.1.bn2.bias"])
    assert torch.equal(encoder.conv1.weight, state["conv1.weight"])


def test_depth_net_counts_training_steps_for_the_ramp():
    """The noise step advances once per training-mode forward and not in evaluation; it is saved with the
    weights (a resumed run continues the ramp). The batch-norm network has no such buffer (its checkpoints keep
    their keys)."""
    net = ResnetDepthNet(norm="randomized_layer", scales=[0], noise_rampup_steps=4)
    image = torch.rand(1, 3, 64, 64)
    net.train()
    net(image)
    net(image)
    net.eval()
    net(image)
    assert int(net.noise_step) == 2 and "noise_step" in net.state_dict()
    net.train()
    net(image)  # the third training step runs at stddev 0.5 (2 / 4)^2 = 0.125
    assert net.encoder.bn1.stddev == 0.125
    assert "noise_step" not in ResnetDepthNet(scales=[0]).state_dict()


# ------------------------------------------------------------------------------------ learned intrinsics
def test_intrinsics_head_for_a_known_bottleneck():
    """Bottleneck b = (0.5, 0.25); focal layer weights [[1, 0], [0, 2]] and bias (0, -1): pre-activations
    (0.5, 0.5 - 1) = (0.5, -0.5), fx = softplus(0.5) W, fy = softplus(-0.5) H. Offset weights [[0.2, 0], [0, -0.4]]
    (no bias): (0.1, -0.1) + 0.5, cx = 0.6 W, cy = 0.4 H. W x H = 416 x 128."""
    head = IntrinsicsHead(2).double()
    with torch.no_grad():
        head.focal.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 2.0]]))
        head.focal.bias.copy_(torch.tensor([0.0, -1.0]))
        head.offset.weight.copy_(torch.tensor([[0.2, 0.0], [0.0, -0.4]]))
    K = head(torch.tensor([[0.5, 0.25]], dtype=DTYPE), height=128, width=416)
    expected = torch.tensor(
        [[softplus(0.5) * 416, 0.0, 0.6 * 416], [0.0, softplus(-0.5) * 128, 0.4 * 128], [0.0, 0.0, 1.0]], dtype=DTYPE
    )
    assert torch.allclose(K[0], expected, atol=1e-12)
    assert head.offset.bias is None


def test_intrinsics_head_starts_at_the_formula_defaults():
    """Zero-initialised layers: fx = ln 2 W, fy = ln 2 H and the principal point 0.5 (W, H), for any bottleneck."""
    K = IntrinsicsHead(512)(torch.rand(3, 512), height=128, width=416)
    expected = torch.tensor([[math.log(2) * 416, 0, 208], [0, math.log(2) * 128, 64], [0, 0, 1]])
    assert torch.allclose(K, expected.expand(3, 3, 3), atol=1e-4)


def test_intrinsics_pyramid_by_hand():
    """fx, fy, cx, cy = 200, 100, 208, 64: scale 1 halves them (100, 50, 104, 32), and the inverse is
    [[1/fx, 0, -cx/fx], [0, 1/fy, -cy/fy]] = [[0.01, 0, -1.04], [0, 0.02, -0.64]] at scale 1."""
    K = torch.tensor([[[200.0, 0.0, 208.0], [0.0, 100.0, 64.0], [0.0, 0.0, 1.0]]], dtype=DTYPE)
    pyramid = intrinsics_pyramid(K, [0, 1])
    K1 = torch.eye(4, dtype=DTYPE)
    K1[0, 0], K1[1, 1], K1[0, 2], K1[1, 2] = 100.0, 50.0, 104.0, 32.0
    inv1 = torch.eye(4, dtype=DTYPE)
    inv1[0, 0], inv1[1, 1], inv1[0, 2], inv1[1, 2] = 0.01, 0.02, -1.04, -0.64
    assert torch.allclose(pyramid[("K", 1)][0], K1) and torch.allclose(pyramid[("inv_K", 1)][0], inv1)
    assert torch.allclose(pyramid[("K", 0)][0, :3, :3], K[0])
    assert torch.allclose(pyramid[("inv_K", 0)] @ pyramid[("K", 0)], torch.eye(4, dtype=DTYPE)[None])


def test_pose_net_returns_the_mean_learned_intrinsics_of_its_passes():
    """With learned intrinsics the pose network returns ("K", s) and ("inv_K", s) for its scales: at the start
    exactly the formula defaults; with a perturbed head, the mean of the two passes' heads, each fed the
    spatial mean of its pair's deepest features (frames [-1, 0] and [0, 1] in temporal order)."""
    torch.manual_seed(0)
    net = ResnetPoseNet(learn_intrinsics=True, scales=[0, 2])
    frames = {f: torch.rand(1, 3, 32, 64) for f in (0, -1, 1)}
    outputs = net(frames, [0, -1, 1])
    assert {("K", 0), ("inv_K", 0), ("K", 2), ("inv_K", 2), ("T", 0, -1), ("T", 0, 1)} == set(outputs)
    defaults = torch.tensor([[math.log(2) * 64, 0, 32], [0, math.log(2) * 32, 16], [0, 0, 1]])
    assert torch.allclose(outputs[("K", 0)][:, :3, :3], defaults.expand(1, 3, 3), atol=1e-4)
    assert torch.allclose(outputs[("K", 2)][:, :2, :3], defaults[:2].expand(1, 2, 3) / 4, atol=1e-4)
    with torch.no_grad():
        net.intrinsics_head.offset.weight.normal_(0, 0.01)
    outputs = net(frames, [0, -1, 1])
    passes = [
        net.intrinsics_head(net._encode(a, b)[2].mean(dim=(2, 3)), 32, 64)
        for a, b in ((frames[-1], frames[0]), (frames[0], frames[1]))
    ]
    assert torch.allclose(outputs[("K", 0)][:, :3, :3], (passes[0] + passes[1]) / 2, atol=1e-5)
    assert not torch.allclose(passes[0], passes[1])


def test_pose_net_without_learned_intrinsics_is_unchanged():
    net = build_network({"name": "resnet_pose"}, "model.pose", scales=[0], frame_ids=[0, 1])
    assert not hasattr(net, "intrinsics_head")
    assert set(net({0: torch.rand(2, 3, 32, 32), 1: torch.rand(2, 3, 32, 32)}, [0, 1])) == {("T", 0, 1)}
