"""Tests of Zhou et al.'s DispNet and PoseExpNet (shapes, output ranges, parameter counts, pose semantics)."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from plgin_train.networks.build import NETWORKS, build_network
from plgin_train.networks.dispnet import DispNet
from plgin_train.networks.posexpnet import PoseExpNet


def conv_params(in_channels: int, out_channels: int, kernel: int, bias: bool = True) -> int:
    """Weights ``k * k * c_in * c_out`` plus ``c_out`` biases (the same for transposed convolutions)."""
    return kernel * kernel * in_channels * out_channels + (out_channels if bias else 0)


def count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


# Every convolution of DispNet as (c_in, c_out, kernel), encoder then decoder; disparity heads last.
DISPNET_CONVS = [
    (3, 32, 7),
    (32, 32, 7),  # conv1a, conv1b
    (32, 64, 5),
    (64, 64, 5),  # conv2
    (64, 128, 3),
    (128, 128, 3),  # conv3
    (128, 256, 3),
    (256, 256, 3),  # conv4
    (256, 512, 3),
    (512, 512, 3),  # conv5
    (512, 512, 3),
    (512, 512, 3),  # conv6
    (512, 512, 3),
    (512, 512, 3),  # conv7
    (512, 512, 3),
    (512 + 512, 512, 3),  # upconv7, iconv7 over concat(upconv7, conv6b)
    (512, 512, 3),
    (512 + 512, 512, 3),  # upconv6, iconv6 (+ conv5b)
    (512, 256, 3),
    (256 + 256, 256, 3),  # upconv5, iconv5 (+ conv4b)
    (256, 128, 3),
    (128 + 128, 128, 3),  # upconv4, iconv4 (+ conv3b)
    (128, 64, 3),
    (64 + 64 + 1, 64, 3),  # upconv3, iconv3 (+ conv2b + upsampled disp at 1/8)
    (64, 32, 3),
    (32 + 32 + 1, 32, 3),  # upconv2, iconv2 (+ conv1b + disp at 1/4)
    (32, 16, 3),
    (16 + 1, 16, 3),  # upconv1, iconv1 (+ disp at 1/2)
]
DISPNET_HEADS = [(128, 1, 3), (64, 1, 3), (32, 1, 3), (16, 1, 3)]


def test_dispnet_parameter_count() -> None:
    """Sum over the layer list above of ``k^2 c_in c_out + c_out``: 31,596,900 parameters.

    With batch norm every non-head convolution drops its ``c_out`` biases and gains a BatchNorm2d with
    ``2 c_out`` parameters (weight and bias), i.e. ``+ c_out`` each: 31,596,900 + 7,072 = 31,603,972
    (7,072 = sum of the c_out above = 2 (32+64+128+256+512+512+512) + 2 (512+512+256+128+64+32+16)).
    """
    plain = sum(conv_params(*c) for c in DISPNET_CONVS + DISPNET_HEADS)
    assert plain == 31_596_900
    assert count(DispNet()) == plain

    with_bn = sum(conv_params(*c, bias=False) + 2 * c[1] for c in DISPNET_CONVS)
    with_bn += sum(conv_params(*c) for c in DISPNET_HEADS)
    assert with_bn == plain + 7_072
    net = DispNet(batch_norm=True)
    assert count(net) == with_bn
    assert sum(isinstance(m, nn.BatchNorm2d) for m in net.modules()) == len(DISPNET_CONVS)


@pytest.mark.parametrize("height,width", [(128, 416), (64, 192), (32, 96)])
def test_dispnet_shapes_and_range(height: int, width: int) -> None:
    """Scale s is exactly (H / 2^s, W / 2^s) even when the encoder's halvings are not exact
    (416 -> 208, 104, 52, 26, 13, 7, 4: the upconvs overshoot 7 -> 14 and 4 -> 8 and are cropped);
    disp = 10 sigmoid + 0.01 lies in (0.01, 10.01)."""
    torch.manual_seed(0)
    net = DispNet()
    with torch.no_grad():
        disps = net(torch.rand(1, 3, height, width))
    assert sorted(disps) == [0, 1, 2, 3]
    for s, disp in disps.items():
        assert disp.shape == (1, 1, height // 2**s, width // 2**s)
        assert disp.min() > 0.01 and disp.max() < 10.01


def test_dispnet_head_formula_and_depth() -> None:
    """With a disparity head's weights zeroed and its bias b, that scale's output is the constant
    ``alpha sigmoid(b) + beta``; for alpha = 2, beta = 0.5, b = ln 3: sigmoid = 3/4, disp = 2, depth = 1/2."""
    net = DispNet(alpha=2.0, beta=0.5)
    head = net.disp_heads[0]  # scale 3
    with torch.no_grad():
        head.weight.zero_()
        head.bias.fill_(math.log(3.0))
        disps = net(torch.rand(2, 3, 32, 64))
    torch.testing.assert_close(disps[3], torch.full((2, 1, 4, 8), 2.0))
    torch.testing.assert_close(net.disp_to_depth(disps[3]), torch.full((2, 1, 4, 8), 0.5))


def test_dispnet_batch_norm_train_and_eval() -> None:
    """vid2depth's variant runs in training mode (batch statistics, batch of 2 so 1x1 maps have 2 values)
    and in eval mode (running statistics) with the same shapes and range."""
    net = DispNet(batch_norm=True)
    image = torch.rand(2, 3, 64, 192)
    train_disps = net(image)
    net.eval()
    with torch.no_grad():
        eval_disps = net(image)
    for s in range(4):
        assert train_disps[s].shape == eval_disps[s].shape == (2, 1, 64 // 2**s, 192 // 2**s)
        assert eval_disps[s].min() > 0.01 and eval_disps[s].max() < 10.01


def test_dispnet_every_parameter_gets_a_gradient() -> None:
    """A loss on all four scales reaches every layer (no unused head or skip)."""
    net = DispNet()
    disps = net(torch.rand(1, 3, 32, 96))
    sum(d.mean() for d in disps.values()).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())


def test_dispnet_registry_and_errors() -> None:
    """Built by name with the framework's injected scales; bad scales, alpha, beta and sizes are refused."""
    net = build_network({"name": "dispnet", "batch_norm": True}, "model.depth", scales=(0, 1, 2, 3), frame_ids=(0,))
    assert isinstance(net, DispNet) and "dispnet" in NETWORKS
    assert net.scales == (0, 1, 2, 3)
    with pytest.raises(ValueError, match=r"dispnet: scales must be \(0, 1, 2, 3\).*got \(0,\)"):
        DispNet(scales=(0,))
    with pytest.raises(ValueError, match="dispnet: scales must be"):
        DispNet(scales=(0, 1, 2, 3, 4))
    with pytest.raises(ValueError, match="dispnet: alpha must be > 0"):
        DispNet(alpha=0.0)
    with pytest.raises(ValueError, match="dispnet: beta must be > 0"):
        DispNet(beta=0.0)
    with pytest.raises(ValueError, match="multiples of 8.*got 36x96"):
        DispNet()(torch.rand(1, 3, 36, 96))
    with pytest.raises(ValueError, match=r"dispnet: image must be \(B, 3, H, W\)"):
        DispNet()(torch.rand(1, 1, 32, 96))


def posexpnet_convs(num_frames: int, explainability: bool) -> list[tuple[int, int, int]]:
    """Every convolution of PoseExpNet as (c_in, c_out, kernel)."""
    sources = num_frames - 1
    convs = [
        (3 * num_frames, 16, 7),
        (16, 32, 5),
        (32, 64, 3),
        (64, 128, 3),
        (128, 256, 3),  # trunk conv1..5
        (256, 256, 3),
        (256, 256, 3),
        (256, 6 * sources, 1),  # conv6, conv7, pose 1x1
    ]
    if explainability:
        convs += [
            (256, 256, 3),
            (256, 128, 3),
            (128, 64, 3),
            (64, 32, 5),
            (32, 16, 7),  # upconv5..upconv1
            # mask heads mask4..mask1: two class logits per source, kernels 3, 3, 5, 7 (the TF original's)
            (128, 2 * sources, 3),
            (64, 2 * sources, 3),
            (32, 2 * sources, 5),
            (16, 2 * sources, 7),
        ]
    return convs


@pytest.mark.parametrize("num_frames,explainability", [(3, True), (3, False), (5, True)])
def test_posexpnet_parameter_count(num_frames: int, explainability: bool) -> None:
    """Sum of ``k^2 c_in c_out + c_out`` over the layer list; N = 3 with masks gives
    (9*16*49+16) + (16*32*25+32) + (32*64*9+64) + (64*128*9+128) + (128*256*9+256) + 2 (256*256*9+256)
    + (256*12+12) + (256*256*9+256) + (256*128*9+128) + (128*64*9+64) + (64*32*25+32) + (32*16*49+16)
    + (128*4*9+4) + (64*4*9+4) + (32*4*25+4) + (16*4*49+4) = 2,639,180 (the TF original's count; the
    PyTorch port's one-channel 3x3 heads would have 8,936 fewer)."""
    frame_ids = (0, -1, 1) if num_frames == 3 else (0, -2, -1, 1, 2)
    expected = sum(conv_params(*c) for c in posexpnet_convs(num_frames, explainability))
    if (num_frames, explainability) == (3, True):
        assert expected == 2_639_180
    assert count(PoseExpNet(explainability=explainability, frame_ids=frame_ids)) == expected


def euler_transform(vec: torch.Tensor) -> torch.Tensor:
    """Plain 4x4 ``[Rx(rx) Ry(ry) Rz(rz) | t]`` of one ``(tx, ty, tz, rx, ry, rz)`` vector."""
    tx, ty, tz, rx, ry, rz = (float(v) for v in vec)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    rot_x = torch.tensor([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]], dtype=torch.float64)
    rot_y = torch.tensor([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]], dtype=torch.float64)
    rot_z = torch.tensor([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    transform = torch.eye(4, dtype=torch.float64)
    transform[:3, :3] = rot_x @ rot_y @ rot_z
    transform[:3, 3] = torch.tensor([tx, ty, tz], dtype=torch.float64)
    return transform


def random_frames(frame_ids: tuple[int, ...], batch: int, height: int, width: int) -> dict[int, torch.Tensor]:
    return {f: torch.rand(batch, 3, height, width) for f in frame_ids}


@pytest.mark.parametrize("frame_ids,height,width", [((0, -1, 1), 64, 192), ((0, -2, -1, 1, 2), 128, 416)])
def test_posexpnet_shapes_masks_and_rigidity(frame_ids: tuple[int, ...], height: int, width: int) -> None:
    """One (B, 4, 4) transform per source, rigid (R^T R = I, det R = 1, last row 0 0 0 1) even for large
    rotations (pose head biases up to 150, i.e. angles up to 1.5 rad after the x0.01, plus image-dependent
    parts from weights scaled x1000); masks (B, 1, H/2^s, W/2^s) in (0, 1) for s = 0..3."""
    torch.manual_seed(0)
    net = PoseExpNet(frame_ids=frame_ids)
    assert net.has_explainability and net.num_input_frames == len(frame_ids)
    with torch.no_grad():
        net.pose_pred.weight.mul_(1000.0)
        net.pose_pred.bias.copy_(torch.linspace(-150.0, 150.0, net.pose_pred.bias.numel()))
        outputs = net(random_frames(frame_ids, 2, height, width), frame_ids)
    sources = [f for f in frame_ids if f != 0]
    expected_keys = {("T", 0, f) for f in sources} | {
        (name, f, s) for name in ("exp_mask", "exp_logit") for f in sources for s in range(4)
    }
    assert set(outputs) == expected_keys
    eye = torch.eye(3).expand(2, 3, 3)
    for f in sources:
        transform = outputs[("T", 0, f)]
        assert transform.shape == (2, 4, 4)
        rotation = transform[:, :3, :3]
        assert (rotation - eye).abs().max() > 0.1  # the rigidity check is not vacuous
        torch.testing.assert_close(rotation.transpose(1, 2) @ rotation, eye, atol=1e-5, rtol=0)
        torch.testing.assert_close(torch.linalg.det(rotation), torch.ones(2), atol=1e-5, rtol=0)
        torch.testing.assert_close(transform[:, 3], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(2, 4))
        for s in range(4):
            mask = outputs[("exp_mask", f, s)]
            assert mask.shape == (2, 1, height // 2**s, width // 2**s)
            assert mask.min() > 0 and mask.max() < 1


def test_posexpnet_mask_is_the_two_class_softmax() -> None:
    """Mask heads with zero weights and biases (l_0, l_1) = (1, 3) for source -1 and (2, -5) for source +1 give
    the 2-class softmax's class 1 everywhere: e^3 / (e^1 + e^3) = sigmoid(2) and sigmoid(-7); the logit output
    is l_1 - l_0 = 2 and -7 at every scale."""
    net = PoseExpNet(frame_ids=(0, -1, 1))
    with torch.no_grad():
        for head in net.mask_heads:
            head.weight.zero_()
            head.bias.copy_(torch.tensor([1.0, 3.0, 2.0, -5.0]))
        outputs = net(random_frames((0, -1, 1), 1, 32, 64), (0, -1, 1))
    for f, difference in ((-1, 2.0), (1, -7.0)):
        for s in range(4):
            logit, mask = outputs[("exp_logit", f, s)], outputs[("exp_mask", f, s)]
            assert logit.shape == mask.shape == (1, 1, 32 // 2**s, 64 // 2**s)
            torch.testing.assert_close(logit, torch.full_like(logit, difference))
            softmax_one = math.exp(difference) / (1 + math.exp(difference))
            torch.testing.assert_close(mask, torch.full_like(mask, softmax_one))


def test_posexpnet_zero_pose_head_gives_identity() -> None:
    """A zeroed 1x1 pose layer outputs zero 6-vectors, i.e. identity transforms, whatever the images."""
    net = PoseExpNet(explainability=False, frame_ids=(0, -1, 1))
    with torch.no_grad():
        net.pose_pred.weight.zero_()
        net.pose_pred.bias.zero_()
        outputs = net(random_frames((0, -1, 1), 3, 32, 96), (0, -1, 1))
    for f in (-1, 1):
        torch.testing.assert_close(outputs[("T", 0, f)], torch.eye(4).expand(3, 4, 4))


def test_posexpnet_vector_layout_scale_and_euler_order() -> None:
    """With the pose layer's weights zeroed, source i's 6-vector is 0.01 times biases 6i..6i+5, read as
    (tx, ty, tz, rx, ry, rz) and turned into [Rx Ry Rz | t], compared with a plain implementation.
    Distinct angles per source make any swap of sources, of components or of the Euler order visible."""
    frame_ids = (0, -1, 1)
    net = PoseExpNet(explainability=False, frame_ids=frame_ids)
    bias = torch.tensor([10.0, -20.0, 30.0, 40.0, -50.0, 60.0, -15.0, 25.0, 5.0, -35.0, 45.0, 55.0])
    with torch.no_grad():
        net.pose_pred.weight.zero_()
        net.pose_pred.bias.copy_(bias)
        outputs = net(random_frames(frame_ids, 2, 32, 64), frame_ids)
    for i, f in enumerate((-1, 1)):
        expected = euler_transform(0.01 * bias[6 * i : 6 * i + 6]).to(torch.float32)
        torch.testing.assert_close(outputs[("T", 0, f)], expected.expand(2, 4, 4), atol=1e-6, rtol=1e-6)


def test_posexpnet_without_explainability() -> None:
    """explainability=False: no masks, has_explainability False, any input size accepted."""
    net = PoseExpNet(explainability=False, frame_ids=(0, -1, 1))
    assert not net.has_explainability
    outputs = net(random_frames((0, -1, 1), 1, 36, 100), (1, 0, -1))
    assert set(outputs) == {("T", 0, -1), ("T", 0, 1)}


def test_posexpnet_every_parameter_gets_a_gradient() -> None:
    """A loss on the transforms and all masks reaches every layer of both branches."""
    net = PoseExpNet(frame_ids=(0, -1, 1))
    with torch.no_grad():
        net.pose_pred.weight.mul_(100.0)
    outputs = net(random_frames((0, -1, 1), 1, 64, 128), (0, -1, 1))
    sum(value.sum() for value in outputs.values()).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())


def test_predict_snippet_returns_target_to_source_in_temporal_order() -> None:
    """For frame_ids (0, -1, 1, -2, 2) (sources deliberately not in temporal order) and a snippet
    [a, b, c, d, e] = frames -2, -1, 0, 1, 2: the result is (B, 4, 4, 4) with entry k = T_{0 -> f_k} for
    f = -2, -1, 1, 2, equal to forward's outputs on the hand-built dict {-2: a, -1: b, 0: c, 1: d, 2: e}."""
    frame_ids = (0, -1, 1, -2, 2)
    torch.manual_seed(0)
    net = PoseExpNet(frame_ids=frame_ids)
    with torch.no_grad():
        net.pose_pred.weight.mul_(100.0)
        a, b, c, d, e = (torch.rand(2, 3, 32, 64) for _ in range(5))
        snippet = net.predict_snippet([a, b, c, d, e])
        outputs = net({-2: a, -1: b, 0: c, 1: d, 2: e}, frame_ids)
    assert snippet.shape == (2, 4, 4, 4)
    for k, f in enumerate((-2, -1, 1, 2)):
        torch.testing.assert_close(snippet[:, k], outputs[("T", 0, f)])
    assert (snippet[:, 0] - snippet[:, 3]).abs().max() > 1e-3  # the sources are distinguishable


def test_posexpnet_registry_and_errors() -> None:
    """Built by name with injected frame_ids; bad frame ids, missing frames, sizes and snippets are refused."""
    net = build_network({"name": "posexpnet", "explainability": False}, "model.pose", frame_ids=(0, -1, 1), scales=(0,))
    assert isinstance(net, PoseExpNet) and "posexpnet" in NETWORKS
    assert net.source_ids == (-1, 1)
    with pytest.raises(ValueError, match="posexpnet: frame_ids must contain the target frame 0"):
        PoseExpNet(frame_ids=(-1, 1))
    with pytest.raises(ValueError, match="posexpnet: frame_ids must not repeat"):
        PoseExpNet(frame_ids=(0, 1, 1))
    with pytest.raises(ValueError, match="posexpnet: frame_ids needs at least one source"):
        PoseExpNet(frame_ids=(0,))
    with pytest.raises(ValueError, match="posexpnet: frame_ids must be integers"):
        PoseExpNet(frame_ids=(0, 1.0))
    net = PoseExpNet(frame_ids=(0, -1, 1))
    frames = random_frames((0, -1, 1), 1, 32, 64)
    with pytest.raises(ValueError, match=r"built for frame_ids \(0, -1, 1\) but called with \(0, 1\)"):
        net(frames, (0, 1))
    with pytest.raises(KeyError, match="no image for frame id -1"):
        net({0: frames[0], 1: frames[1]}, (0, -1, 1))
    with pytest.raises(ValueError, match=r"frames\[1\] must be \(B, 3, H, W\)"):
        net({**frames, 1: torch.rand(1, 3, 32, 32)}, (0, -1, 1))
    with pytest.raises(ValueError, match="multiples of 8.*got 36x64"):
        net(random_frames((0, -1, 1), 1, 36, 64), (0, -1, 1))
    with pytest.raises(ValueError, match="predict_snippet expects 3 frames"):
        net.predict_snippet([frames[0], frames[1]])


def test_posexpnet_slim_batch_norm() -> None:
    """batch_norm (vid2depth): the same parameter count (each conv bias becomes a beta); in training every
    trunk and pose layer's pre-ReLU output is (x - mean) / sqrt(var + 1e-3) + beta per channel over (B, H, W),
    with the biased variance (checked by hand on conv1), and the running mean moves by 1e-3 of the batch mean
    (decay 0.999); in eval the running statistics are used."""
    from plgin_train.networks.posexpnet import SlimBatchNorm2d

    plain = PoseExpNet(explainability=False, frame_ids=(0, -1, 1))
    normed = PoseExpNet(explainability=False, batch_norm=True, frame_ids=(0, -1, 1))
    assert count(plain) == count(normed)
    norms = [m for m in normed.modules() if isinstance(m, SlimBatchNorm2d)]
    assert len(norms) == 7 and all(not hasattr(m, "weight") for m in norms)
    torch.manual_seed(0)
    x = torch.randn(3, 4, 5, 6, dtype=torch.float64)
    bn = SlimBatchNorm2d(4).double()
    with torch.no_grad():
        bn.beta.copy_(torch.tensor([0.5, -1.0, 0.0, 2.0], dtype=torch.float64))
    mean = x.mean(dim=(0, 2, 3), keepdim=True)
    var = ((x - mean) ** 2).mean(dim=(0, 2, 3), keepdim=True)
    expected = (x - mean) / torch.sqrt(var + 1e-3) + bn.beta.view(1, -1, 1, 1)
    torch.testing.assert_close(bn(x), expected, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(bn.norm.running_mean, 1e-3 * mean.flatten(), rtol=1e-12, atol=1e-15)
    bn.eval()
    running = bn.norm.running_mean.view(1, -1, 1, 1), bn.norm.running_var.view(1, -1, 1, 1)
    torch.testing.assert_close(bn(x), (x - running[0]) / torch.sqrt(running[1] + 1e-3) + bn.beta.view(1, -1, 1, 1))
    frames = random_frames((0, -1, 1), 2, 64, 128)
    outputs = normed(frames, (0, -1, 1))
    assert outputs[("T", 0, 1)].shape == (2, 4, 4)
    assert all(conv[0].bias is None for conv in list(normed.trunk) + list(normed.pose_convs))
