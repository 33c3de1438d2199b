"""Tests of monodepth2's networks: shapes, hand-derived parameter counts, local ImageNet loading, pose conventions."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
import torchvision
from torch import nn

from plgin_train.geometry.pose import axis_angle_to_matrix, invert_transform, make_transform
from plgin_train.networks import NETWORKS, build_network
from plgin_train.networks.depth_decoder import DepthDecoder
from plgin_train.networks.monodepth2 import PoseCNN, ResnetDepthNet, ResnetPoseNet, count_parameters
from plgin_train.networks.pose_decoder import PoseDecoder
from plgin_train.networks.resnet_encoder import ResnetEncoder

RESNET18_CHANNELS = [64, 64, 128, 256, 512]


def conv_params(in_channels: int, out_channels: int, kernel: int, bias: bool = True) -> int:
    """Weights and biases of one convolution: in * out * k^2 (+ out)."""
    return in_channels * out_channels * kernel * kernel + (out_channels if bias else 0)


def resnet18_feature_params(input_channels: int = 3) -> int:
    """ResNet18 without fc, counted layer by layer.

    conv1 7x7 (no bias) + bn1 (2 x 64); each BasicBlock is two 3x3 convolutions without bias, each with a
    batch norm (weight + bias = 2 C), and the first block of layers 2-4 has a 1x1 downsampling convolution
    with its batch norm. Layers 1..4 have 64, 128, 256, 512 channels and two blocks each. This gives
    9,408 + 128 + 147,968 + 525,568 + 2,099,712 + 8,393,728 = 11,176,512 for RGB input.
    """
    total = conv_params(input_channels, 64, 7, bias=False) + 2 * 64
    in_channels = 64
    for channels in (64, 128, 256, 512):
        for block in range(2):
            block_in = in_channels if block == 0 else channels
            total += conv_params(block_in, channels, 3, bias=False) + 2 * channels
            total += conv_params(channels, channels, 3, bias=False) + 2 * channels
            if block == 0 and block_in != channels:
                total += conv_params(block_in, channels, 1, bias=False) + 2 * channels
        in_channels = channels
    return total


def test_count_parameters_of_a_single_convolution() -> None:
    """A 3 -> 4 3x3 convolution has 3 * 4 * 9 + 4 = 112 parameters."""
    assert count_parameters(nn.Conv2d(3, 4, 3)) == 112


def test_resnet18_encoder_parameter_count() -> None:
    """11,176,512 = torchvision's ResNet18 (11,689,512) minus its fc (512 * 1000 + 1000)."""
    assert resnet18_feature_params() == 11_176_512
    encoder = ResnetEncoder(18)
    assert count_parameters(encoder) == 11_176_512
    assert count_parameters(torchvision.models.resnet18(weights=None)) - 513_000 == 11_176_512
    assert encoder.num_ch_enc == RESNET18_CHANNELS


def test_pose_encoder_takes_six_channels() -> None:
    """num_input_images=2 widens conv1 to 6 input channels: 64 * 3 * 49 = 9,408 more parameters."""
    encoder = ResnetEncoder(18, num_input_images=2)
    assert encoder.conv1.weight.shape == (64, 6, 7, 7)
    assert count_parameters(encoder) == resnet18_feature_params(input_channels=6) == 11_176_512 + 9_408
    features = encoder(torch.rand(1, 6, 64, 192))
    assert [f.shape[1] for f in features] == RESNET18_CHANNELS


def test_depth_decoder_parameter_count() -> None:
    """Stage i has ConvBlock(prev -> dec[i]) and ConvBlock(dec[i] + skip -> dec[i]), heads Conv3x3(dec[s] -> 1).

    With encoder channels [64, 64, 128, 256, 512] and dec = [16, 32, 64, 128, 256] (all 3x3 with bias):
    stage 4: 512->256 and 512->256: 2 x 1,179,904; stage 3: 256->128 and 256->128: 2 x 295,040;
    stage 2: 128->64 and 128->64: 2 x 73,792; stage 1: 64->32 (18,464) and 96->32 (27,680);
    stage 0: 32->16 (4,624) and 16->16 (2,320); heads 16, 32, 64, 128 -> 1: 145 + 289 + 577 + 1,153.
    Total 3,152,724 (monodepth2's "~3.15 M").
    """
    dec = [16, 32, 64, 128, 256]
    enc = RESNET18_CHANNELS
    hand = 0
    for i in range(5):
        previous = enc[4] if i == 4 else dec[i + 1]
        skip = enc[i - 1] if i > 0 else 0
        hand += conv_params(previous, dec[i], 3) + conv_params(dec[i] + skip, dec[i], 3)
    hand += sum(conv_params(dec[s], 1, 3) for s in range(4))
    assert hand == 3_152_724
    assert count_parameters(DepthDecoder(enc)) == hand


def test_pose_decoder_parameter_count() -> None:
    """1x1 512->256 (131,328) + 3x3 256->256 twice (2 x 590,080) + 1x1 256->6 (1,542) = 1,313,030."""
    hand = conv_params(512, 256, 1) + 2 * conv_params(256, 256, 3) + conv_params(256, 6, 1)
    assert hand == 1_313_030
    assert count_parameters(PoseDecoder(RESNET18_CHANNELS)) == hand


@pytest.mark.parametrize("height, width", [(64, 192), (96, 320)])
def test_depth_output_shapes(height: int, width: int) -> None:
    """One disparity per scale s in 0..3, at 1 / 2^s of the input, strictly inside (0, 1) (sigmoid)."""
    net = ResnetDepthNet(scales=(0, 1, 2, 3))
    disps = net(torch.rand(2, 3, height, width))
    assert sorted(disps) == [0, 1, 2, 3]
    for s, disp in disps.items():
        assert disp.shape == (2, 1, height // 2**s, width // 2**s)
        assert disp.min() > 0 and disp.max() < 1


def test_depth_net_respects_scales_and_size_rule() -> None:
    """Only the requested scales are produced; sizes that are not multiples of 32 are refused."""
    net = ResnetDepthNet(scales=[0, 2])
    assert sorted(net(torch.rand(1, 3, 64, 192))) == [0, 2]
    with pytest.raises(ValueError, match="multiples of 32, got 64x200"):
        net(torch.rand(1, 3, 64, 200))


def test_disp_to_depth_bounds() -> None:
    """disp 0 -> 1 / (1/100) = 100; disp 1 -> 1 / (1/0.1) = 0.1; disp 0.5 -> 1 / (0.01 + 9.99 / 2) = 1 / 5.005."""
    net = ResnetDepthNet(min_depth=0.1, max_depth=100.0)
    depth = net.disp_to_depth(torch.tensor([0.0, 1.0, 0.5], dtype=torch.float64))
    assert torch.allclose(depth, torch.tensor([100.0, 0.1, 1 / 5.005], dtype=torch.float64), rtol=1e-12, atol=0)


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="min_depth=10.0, max_depth=1.0"):
        ResnetDepthNet(min_depth=10.0, max_depth=1.0)
    with pytest.raises(ValueError, match="num_layers must be one of .*got 19"):
        ResnetEncoder(19)
    with pytest.raises(ValueError, match=r"scales must be a non-empty subset of 0..4, got \[5\]"):
        ResnetDepthNet(scales=[5])


@pytest.fixture(scope="module")
def resnet18_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, torch.Tensor]]:
    """A randomly initialised torchvision ResNet18 state_dict saved under torchvision's file name."""
    torch.manual_seed(0)
    state = torchvision.models.resnet18(weights=None).state_dict()
    path = tmp_path_factory.mktemp("weights") / "resnet18-f37072fd.pth"
    torch.save(state, path)
    return path, state


def test_pretrained_weights_are_loaded(resnet18_file: tuple[Path, dict[str, torch.Tensor]]) -> None:
    """Every encoder tensor equals the file's tensor of the same name (fc is not part of the encoder)."""
    path, state = resnet18_file
    encoder = ResnetEncoder(18, pretrained=str(path))
    own = encoder.state_dict()
    assert set(state) - set(own) == {"fc.weight", "fc.bias"}
    for key, value in own.items():
        assert torch.equal(value, state[key]), key


def test_pretrained_pose_encoder_tiles_conv1(resnet18_file: tuple[Path, dict[str, torch.Tensor]]) -> None:
    """conv1 of a 2-image encoder is [W, W] / 2 along input channels, so two equal images act as one."""
    path, state = resnet18_file
    pose = ResnetPoseNet(pretrained=str(path))
    expected = torch.cat([state["conv1.weight"], state["conv1.weight"]], dim=1) / 2
    assert torch.equal(pose.encoder.conv1.weight, expected)
    assert torch.equal(pose.encoder.layer4[1].conv2.weight, state["layer4.1.conv2.weight"])

    single = ResnetEncoder(18, pretrained=str(path)).eval()
    pose.encoder.eval()
    image = torch.rand(1, 3, 64, 64)
    # The normalisation is elementwise, so the stacked pair normalises to the stacked normalised image and
    # conv1 sums W/2 x + W/2 x = W x: the first activation f0 is that of one image (to float32 rounding).
    pair_f0 = pose.encoder(torch.cat([image, image], dim=1))[0]
    assert torch.allclose(pair_f0, single(image)[0], rtol=1e-5, atol=1e-5)


def test_pretrained_file_without_batch_counters(
    tmp_path: Path, resnet18_file: tuple[Path, dict[str, torch.Tensor]]
) -> None:
    """Old torchvision files lack BatchNorm's num_batches_tracked: they load; any other missing key is an error."""
    _, state = resnet18_file
    old_format = {k: v for k, v in state.items() if not k.endswith("num_batches_tracked")}
    path = tmp_path / "old.pth"
    torch.save(old_format, path)
    assert torch.equal(ResnetEncoder(18, pretrained=str(path)).bn1.running_var, state["bn1.running_var"])

    del old_format["layer3.1.bn2.weight"]
    torch.save(old_format, path)
    with pytest.raises(ValueError, match="missing keys: layer3.1.bn2.weight"):
        ResnetEncoder(18, pretrained=str(path))


def test_depth_net_routes_pretrained(resnet18_file: tuple[Path, dict[str, torch.Tensor]]) -> None:
    path, state = resnet18_file
    net = ResnetDepthNet(pretrained=str(path))
    assert torch.equal(net.encoder.conv1.weight, state["conv1.weight"])


def test_missing_pretrained_file_names_path_and_download(tmp_path: Path) -> None:
    missing = tmp_path / "resnet18-f37072fd.pth"
    expected = f"not found at '{missing}'.*resnet18-f37072fd.pth.*'imagenet' .*null"
    with pytest.raises(FileNotFoundError, match=expected):
        ResnetEncoder(18, pretrained=str(missing))


def test_mismatched_pretrained_file_names_keys(tmp_path: Path) -> None:
    """A ResNet34 file has extra blocks (layer1.2, ...); a ResNet50 file has bottleneck shapes and conv3 keys."""
    path34 = tmp_path / "resnet34-b627a593.pth"
    torch.save(torchvision.models.resnet34(weights=None).state_dict(), path34)
    with pytest.raises(ValueError, match=f"'{path34}' does not match a ResNet18 encoder.*unexpected keys: layer1.2"):
        ResnetEncoder(18, pretrained=str(path34))

    path50 = tmp_path / "resnet50-0676ba61.pth"
    torch.save(torchvision.models.resnet50(weights=None).state_dict(), path50)
    expected = r"wrong shapes: layer1.0.conv1.weight \(64, 64, 1, 1\) in the file vs \(64, 64, 3, 3\)"
    with pytest.raises(ValueError, match=expected):
        ResnetEncoder(18, pretrained=str(path50))


def test_pretrained_file_that_is_not_a_state_dict(tmp_path: Path) -> None:
    path = tmp_path / "tensor.pth"
    torch.save(torch.zeros(3), path)
    with pytest.raises(ValueError, match=f"'{path}' does not hold a state_dict"):
        ResnetEncoder(18, pretrained=str(path))


def frames_at(height: int = 64, width: int = 192, batch: int = 2, seed: int = 0) -> dict[int, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    return {f: torch.rand(batch, 3, height, width, generator=generator) for f in (-1, 0, 1)}


def assert_rigid(T: torch.Tensor) -> None:
    """R^T R = I, det R = 1 (to float32 and Rodrigues-eps precision), last row [0, 0, 0, 1]."""
    R = T[:, :3, :3]
    assert torch.allclose(R.transpose(-1, -2) @ R, torch.eye(3).expand_as(R), rtol=0, atol=1e-5)
    assert torch.allclose(torch.linalg.det(R), torch.ones(T.shape[0]), rtol=0, atol=1e-5)
    assert torch.equal(T[:, 3], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(T.shape[0], 4))


def test_pose_net_directions() -> None:
    """("T", 0, 1) is the prediction of [0, 1]; ("T", 0, -1) is the inverse of the prediction of [-1, 0]."""
    torch.manual_seed(0)
    net = ResnetPoseNet().eval()
    frames = frames_at()
    with torch.no_grad():
        outputs = net(frames, [0, -1, 1])
        forward_pair = net.predict_pair(frames[0], frames[1])
        backward_pair = net.predict_pair(frames[-1], frames[0])
    assert set(outputs) == {("T", 0, -1), ("T", 0, 1)}
    for T in outputs.values():
        assert T.shape == (2, 4, 4)
        assert_rigid(T)
    assert torch.allclose(outputs[("T", 0, 1)], forward_pair, rtol=0, atol=1e-6)
    assert torch.allclose(outputs[("T", 0, -1)], invert_transform(backward_pair), rtol=0, atol=1e-6)
    # A random network predicts a non-trivial motion, so the inversion above is actually exercised.
    assert (backward_pair[:, :3, 3]).abs().max() > 1e-5


def test_pose_net_zero_last_layer_gives_identity() -> None:
    """Zero weights and bias in the final 1x1 convolution give axis-angle 0 and translation 0: identity."""
    net = ResnetPoseNet()
    nn.init.zeros_(net.decoder.last_layer.weight)
    nn.init.zeros_(net.decoder.last_layer.bias)
    outputs = net(frames_at(), [0, -1, 1])
    for T in outputs.values():
        assert torch.equal(T, torch.eye(4).expand(2, 4, 4))


def test_pose_net_output_layout_and_scale() -> None:
    """With zero weights the output is 0.01 * bias: channels 0-2 axis-angle, 3-5 translation.

    Bias (0, 0, 100 a, 100 tx, 100 ty, 100 tz) gives a rotation by a about z and translation t for the
    pair [0, 1] (used as ("T", 0, 1) = [Rz(a) | t]) and for [-1, 0] (inverted: [Rz(-a) | -Rz(-a) t]).
    """
    angle, t = 0.2, torch.tensor([0.5, -0.25, 1.0])
    net = ResnetPoseNet()
    nn.init.zeros_(net.decoder.last_layer.weight)
    with torch.no_grad():
        net.decoder.last_layer.bias.copy_(torch.cat([torch.tensor([0.0, 0.0, angle]), t]) * 100)
        outputs = net(frames_at(batch=1), [0, -1, 1])
    c, s = math.cos(angle), math.sin(angle)
    rz = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    expected_forward = make_transform(rz, t)
    expected_backward = make_transform(rz.T, -(rz.T @ t))
    assert torch.allclose(outputs[("T", 0, 1)][0], expected_forward, rtol=0, atol=1e-5)
    assert torch.allclose(outputs[("T", 0, -1)][0], expected_backward, rtol=0, atol=1e-5)


def test_pose_net_missing_frame() -> None:
    frames = frames_at()
    del frames[1]
    with pytest.raises(KeyError, match="no image for frame id 1"):
        ResnetPoseNet()(frames, [0, -1, 1])


def test_posecnn_outputs_and_layout() -> None:
    """One motion per source in frame_ids order, used directly: zero weights + bias b give 0.01 b per slot."""
    net = PoseCNN(frame_ids=[0, -1, 1])
    frames = frames_at(height=32, width=96)
    outputs = net(frames, [0, -1, 1])
    assert set(outputs) == {("T", 0, -1), ("T", 0, 1)}
    for T in outputs.values():
        assert_rigid(T)

    nn.init.zeros_(net.pose_conv.weight)
    slot_minus = torch.tensor([0.0, 0.0, 0.0, 1.0, 2.0, 3.0])
    slot_plus = torch.tensor([0.0, 0.3, 0.0, -1.0, 0.0, 0.5])
    with torch.no_grad():
        net.pose_conv.bias.copy_(torch.cat([slot_minus, slot_plus]) * 100)
        outputs = net(frames, [0, -1, 1])
    assert torch.allclose(outputs[("T", 0, -1)][0], make_transform(torch.eye(3), slot_minus[3:]), rtol=0, atol=1e-5)
    ry = axis_angle_to_matrix(slot_plus[:3])
    assert torch.allclose(outputs[("T", 0, 1)][0], make_transform(ry, slot_plus[3:]), rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="built for 3 frames"):
        net({0: frames[0], 1: frames[1]}, [0, 1])


def test_posecnn_parameter_count() -> None:
    """Seven strided convolutions (3N = 9 input channels) plus the 1x1 head 256 -> 12, all with bias."""
    channels = [9, 16, 32, 64, 128, 256, 256, 256]
    kernels = [7, 5, 3, 3, 3, 3, 3]
    hand = sum(conv_params(channels[i], channels[i + 1], kernels[i]) for i in range(7)) + conv_params(256, 12, 1)
    assert count_parameters(PoseCNN(frame_ids=[0, -1, 1])) == hand


def test_registered_and_built_from_config() -> None:
    """The registry builds each network; injected keywords the class does not take are dropped."""
    assert {"resnet_depth", "resnet_pose", "posecnn"} <= set(NETWORKS.names())
    spec = {"name": "resnet_depth", "max_depth": 80.0}
    depth = build_network(spec, "model.depth", scales=[0, 1], frame_ids=[0, -1, 1])
    assert isinstance(depth, ResnetDepthNet) and depth.scales == [0, 1] and depth.max_depth == 80.0
    pose = build_network({"name": "resnet_pose"}, "model.pose", scales=[0, 1], frame_ids=[0, -1, 1])
    assert isinstance(pose, ResnetPoseNet) and pose.num_input_frames == 2
    cnn = build_network({"name": "posecnn"}, "model.pose", scales=[0], frame_ids=[0, -2, -1, 1, 2])
    assert isinstance(cnn, PoseCNN) and cnn.num_input_frames == 5
