"""monodepth2's registered networks: ResNet depth network, separate-ResNet pose network, PoseCNN.

``resnet_depth``: ``ResnetEncoder`` + ``DepthDecoder``; ``disp`` is the sigmoid output and
``depth = 1 / (1/max_depth + (1/min_depth - 1/max_depth) disp)``. With ``norm: randomized_layer`` (the Gordon
rows) the encoder's batch norms are Gordon et al.'s randomised layer norms, whose training noise ramps up with
the number of training-mode forward passes (one per optimiser step; kept in the ``noise_step`` buffer, so a
resumed run continues the ramp).

``resnet_pose`` (monodepth2's default "separate_resnet"): a second ResNet encoder whose ``conv1`` takes two
stacked frames, and a ``PoseDecoder`` predicting one motion per pair. Frames are always fed in temporal
order and the prediction for the pair ``[a, b]`` (``a`` earlier) is used as ``("T", a, b)``, the map of
camera-``a`` points into camera ``b``:

* source ``f > 0``: input ``[0, f]``, prediction ``M`` used as ``("T", 0, f)`` directly; this is how
  monodepth2's photometric loss uses it (it projects frame-0 points with ``K M``), which defines what the
  network learns;
* source ``f < 0``: input ``[f, 0]``, whose prediction is therefore ``("T", f, 0)``; its exact inverse
  ``R^T T(-t)`` is ``("T", 0, f)``.

With ``learn_intrinsics`` (Gordon et al., ``plgin_train.networks.intrinsics_head``) each pass also predicts
the camera intrinsics from its bottleneck; ``forward`` returns their mean over its passes (one per source) as
``("K", s)`` / ``("inv_K", s)`` for every scale, which the losses then use instead of the batch's calibration
(``plgin_train.losses.common.fetch_intrinsics``).

So both transforms map frame-0 camera points into the source camera (``plgin_train.schema``), and
``predict_pair(earlier, later)`` is ``("T", earlier, later)`` for any pair, which lets the pose evaluator
chain pairs. Note that this is the inverse of the later camera's pose in the earlier camera's coordinates
(KITTI ``poses/NN.txt`` stores poses, i.e. ``("T", later, earlier)``).

``posecnn``: the architecture of monodepth2's alternative pose network (``networks/pose_cnn.py``), one small
CNN over all frames stacked, predicting ``("T", 0, f)`` for every source directly (no inversion), as a
multi-frame pose network. It is not monodepth2's PoseCNN training path: there (``trainer.py``,
``generate_images_pred``) the predicted translation is multiplied by the mean inverse depth of each scale's
depth map (a rule taken from Wang et al. 2018), so the motion differs per scale, and with all frames as input
every source uses the first output slot (inverted for negative ids). Neither is reproduced: this framework
has one ``("T", 0, f)`` per source shared by every scale and every loss (``plgin_train.schema``), and no
config uses ``posecnn``.

All networks take images in [0, 1] and normalise them with ``(x - 0.45) / 0.225``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import Tensor, nn

from plgin_train.geometry.pose import pose_vec_to_transform
from plgin_train.networks.build import NETWORKS, DepthNet, PoseNet
from plgin_train.networks.depth_decoder import DepthDecoder
from plgin_train.networks.intrinsics_head import IntrinsicsHead, intrinsics_pyramid
from plgin_train.networks.layer_norm import NOISE_RAMPUP_STEPS, noise_stddev, set_noise_stddev
from plgin_train.networks.pose_decoder import POSE_SCALE, PoseDecoder
from plgin_train.networks.resnet_encoder import ResnetEncoder, normalize_image

#: The depth network's input height and width must be multiples of this (the encoder's total stride).
RESNET_STRIDE = 32

POSECNN_CHANNELS = (16, 32, 64, 128, 256, 256, 256)
POSECNN_KERNELS = (7, 5, 3, 3, 3, 3, 3)


def count_parameters(module: nn.Module) -> int:
    """Number of scalar parameters of ``module`` (each shared parameter counted once)."""
    return sum(p.numel() for p in module.parameters())


def _check_frames(frames: Mapping[int, Tensor], frame_ids: Sequence[int], network: str) -> list[int]:
    """Validate the pose-network inputs and return the source ids (frame ids other than 0) in order."""
    if 0 not in frame_ids:
        raise ValueError(f"{network}: frame_ids must contain the target frame 0, got {list(frame_ids)}")
    if len(set(frame_ids)) != len(frame_ids):
        raise ValueError(f"{network}: frame_ids must be distinct, got {list(frame_ids)}")
    for f in frame_ids:
        if f not in frames:
            raise KeyError(f"{network}: frames has no image for frame id {f} (has {sorted(frames)})")
        if frames[f].dim() != 4 or frames[f].shape[1] != 3:
            raise ValueError(f"{network}: frames[{f}] must have shape (B, 3, H, W), got {tuple(frames[f].shape)}")
    return [f for f in frame_ids if f != 0]


@NETWORKS.register("resnet_depth")
class ResnetDepthNet(DepthNet):
    """monodepth2's depth network (see the module docstring).

    Args:
        num_layers: ResNet depth (18, 34, 50, 101, 152).
        pretrained: ``imagenet`` (torchvision's cache, downloaded on first use), the path of a local torchvision
            ImageNet checkpoint for that depth, or None (from scratch); see ``networks.resnet_encoder``.
        min_depth: depth of disparity 1.
        max_depth: depth of disparity 0.
        norm: encoder normalisation, ``batch`` (monodepth2) or ``randomized_layer`` (Gordon et al.).
        noise_rampup_steps: with ``randomized_layer``, training steps over which the noise ramps up (10000).
        scales: output scales in 0..4 (injected by the framework from ``model.scales``).
    """

    def __init__(
        self,
        *,
        num_layers: int = 18,
        pretrained: str | None = None,
        min_depth: float = 0.1,
        max_depth: float = 100.0,
        norm: str = "batch",
        noise_rampup_steps: int = NOISE_RAMPUP_STEPS,
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        if not 0 < min_depth < max_depth:
            raise ValueError(f"need 0 < min_depth < max_depth, got min_depth={min_depth}, max_depth={max_depth}")
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.scales = list(scales)
        self.encoder = ResnetEncoder(num_layers, num_input_images=1, pretrained=pretrained, norm=norm)
        self.decoder = DepthDecoder(self.encoder.num_ch_enc, scales=self.scales)
        self.noise_rampup_steps = noise_rampup_steps
        if norm == "randomized_layer":
            # Only this variant has the buffer, so batch-norm checkpoints keep their keys.
            self.register_buffer("noise_step", torch.zeros((), dtype=torch.int64))

    def forward(self, image: Tensor) -> dict[int, Tensor]:
        """Disparities of an image batch.

        Args:
            image: (B, 3, H, W) in [0, 1], H and W multiples of 32.

        Returns:
            ``{s: disp (B, 1, H / 2^s, W / 2^s)}`` in (0, 1) for every scale.
        """
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"ResnetDepthNet expects images of shape (B, 3, H, W), got {tuple(image.shape)}")
        height, width = image.shape[-2:]
        if height % RESNET_STRIDE or width % RESNET_STRIDE:
            raise ValueError(
                f"ResnetDepthNet needs height and width that are multiples of {RESNET_STRIDE}, got {height}x{width}"
            )
        if self.training and hasattr(self, "noise_step"):
            set_noise_stddev(self.encoder, noise_stddev(int(self.noise_step), self.noise_rampup_steps))
            self.noise_step += 1
        return self.decoder(self.encoder(image))

    def disp_to_depth(self, disp: Tensor) -> Tensor:
        """``1 / (1/max_depth + (1/min_depth - 1/max_depth) disp)``: disp 0 -> max_depth, 1 -> min_depth."""
        min_disp = 1.0 / self.max_depth
        max_disp = 1.0 / self.min_depth
        return 1.0 / (min_disp + (max_disp - min_disp) * disp)


@NETWORKS.register("resnet_pose")
class ResnetPoseNet(PoseNet):
    """monodepth2's separate-ResNet pose network, one pass per frame pair (see the module docstring).

    Args:
        num_layers: ResNet depth of the pose encoder.
        pretrained: ``imagenet``, a local torchvision ImageNet checkpoint for that depth, or None, as for the
            depth network (``conv1`` is tiled over the two frames and halved).
        learn_intrinsics: also predict the intrinsics (Gordon et al.; see the module docstring).
        scales: scales of the returned ``("K", s)`` (injected by the framework from ``model.scales``).
    """

    #: Frames per network pass.
    num_input_frames: int = 2

    def __init__(
        self,
        *,
        num_layers: int = 18,
        pretrained: str | None = None,
        learn_intrinsics: bool = False,
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        self.encoder = ResnetEncoder(num_layers, num_input_images=2, pretrained=pretrained)
        self.decoder = PoseDecoder(self.encoder.num_ch_enc, num_input_features=1, num_frames_to_predict_for=1)
        self.learn_intrinsics = learn_intrinsics
        self.scales = list(scales)
        if learn_intrinsics:
            self.intrinsics_head = IntrinsicsHead(self.encoder.num_ch_enc[-1])

    def _encode(self, first: Tensor, second: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Axis-angle (B, 3), translation (B, 3) and deepest features (B, C, h, w) of the pair ``[first, second]``."""
        features = self.encoder(torch.cat([first, second], dim=1))
        axis_angle, translation = self.decoder([features[-1]])
        return axis_angle[:, 0], translation[:, 0], features[-1]

    def _motion(self, first: Tensor, second: Tensor) -> tuple[Tensor, Tensor]:
        """Axis-angle and translation, each (B, 3), predicted from the pair ``[first, second]``."""
        axis_angle, translation, _ = self._encode(first, second)
        return axis_angle, translation

    def predict_pair(self, earlier: Tensor, later: Tensor) -> Tensor:
        """``("T", earlier, later)``: the map of earlier-camera points into the later camera.

        The network sees ``[earlier, later]`` in that order, the same input as for source ``+1`` in training,
        where the prediction is used as ``("T", 0, +1)``; so it is the transform of the earlier camera's
        points into the later camera. The later camera's pose in the earlier camera's coordinates is its
        inverse.

        Args:
            earlier: (B, 3, H, W) image in [0, 1].
            later: (B, 3, H, W) image in [0, 1].

        Returns:
            (B, 4, 4) rigid transform.
        """
        return pose_vec_to_transform(*self._motion(earlier, later))

    def forward(self, frames: Mapping[int, Tensor], frame_ids: Sequence[int]) -> dict[tuple[str, int, int], Tensor]:
        """Transforms of the target camera into every source camera.

        Args:
            frames: ``{f: (B, 3, H, W)}`` images in [0, 1] for every frame id.
            frame_ids: frame offsets; 0 is the target.

        Returns:
            ``{("T", 0, f): (B, 4, 4)}`` for every source ``f``; with ``learn_intrinsics`` also
            ``("K", s)`` and ``("inv_K", s)`` (B, 4, 4) for every scale, from the mean of the passes' intrinsics.
        """
        outputs: dict[tuple, Tensor] = {}
        sources = _check_frames(frames, frame_ids, type(self).__name__)
        intrinsics = []
        height, width = frames[0].shape[-2:]
        for f in sources:
            first, second = (frames[f], frames[0]) if f < 0 else (frames[0], frames[f])
            axis_angle, translation, features = self._encode(first, second)
            outputs[("T", 0, f)] = pose_vec_to_transform(axis_angle, translation, invert=f < 0)
            if self.learn_intrinsics:
                intrinsics.append(self.intrinsics_head(features.mean(dim=(2, 3)), height, width))
        if self.learn_intrinsics:
            outputs.update(intrinsics_pyramid(torch.stack(intrinsics).mean(0), self.scales))
        return outputs


@NETWORKS.register("posecnn")
class PoseCNN(PoseNet):
    """The network of monodepth2's "posecnn" (without its depth-scaled translation, see the module docstring):
    one network over all frames, one motion per source.

    Input: the target then the sources, in the order of ``frame_ids`` (3 N channels). Seven stride-2
    convolutions (channels 16, 32, 64, 128, 256, 256, 256; kernels 7, 5, 3, 3, 3, 3, 3; padding k // 2;
    ReLU), a 1x1 convolution to ``6 (N - 1)``, the spatial mean, times 0.01. Output ``i`` is
    ``(axis-angle, translation)`` of the ``i``-th source and is used as ``("T", 0, f)`` without inversion: the
    direction is whatever the photometric loss makes of it (target points into the source, as in
    Zhou et al.). Output slots follow the order of the source ids in ``frame_ids``, so callers must keep one
    order (the config's). Inputs are normalised like the ResNet networks' (a choice made here, for one
    input convention across monodepth2's networks).

    Args:
        frame_ids: frame offsets with 0 (injected by the framework from ``data.frame_ids``); only their number
            N fixes the architecture.
    """

    def __init__(self, *, frame_ids: Sequence[int] = (0, -1, 1)) -> None:
        super().__init__()
        if 0 not in frame_ids or len(frame_ids) < 2:
            raise ValueError(f"PoseCNN: frame_ids must contain 0 and at least one source, got {list(frame_ids)}")
        self.num_input_frames = len(frame_ids)
        layers: list[nn.Module] = []
        in_channels = 3 * self.num_input_frames
        for channels, kernel in zip(POSECNN_CHANNELS, POSECNN_KERNELS):
            layers += [nn.Conv2d(in_channels, channels, kernel, stride=2, padding=kernel // 2), nn.ReLU(inplace=True)]
            in_channels = channels
        self.convs = nn.Sequential(*layers)
        self.pose_conv = nn.Conv2d(in_channels, 6 * (self.num_input_frames - 1), kernel_size=1)

    def forward(self, frames: Mapping[int, Tensor], frame_ids: Sequence[int]) -> dict[tuple[str, int, int], Tensor]:
        """Transforms of the target camera into every source camera.

        Args:
            frames: ``{f: (B, 3, H, W)}`` images in [0, 1] for every frame id.
            frame_ids: N frame offsets with 0 (the N of construction).

        Returns:
            ``{("T", 0, f): (B, 4, 4)}`` for every source ``f``.
        """
        sources = _check_frames(frames, frame_ids, type(self).__name__)
        if len(frame_ids) != self.num_input_frames:
            raise ValueError(f"PoseCNN was built for {self.num_input_frames} frames, got frame_ids {list(frame_ids)}")
        stacked = torch.cat([frames[0]] + [frames[f] for f in sources], dim=1)
        out = POSE_SCALE * self.pose_conv(self.convs(normalize_image(stacked))).mean(dim=(2, 3))
        out = out.view(-1, len(sources), 6)
        return {("T", 0, f): pose_vec_to_transform(out[:, i, :3], out[:, i, 3:]) for i, f in enumerate(sources)}
