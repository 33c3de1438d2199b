"""PoseExpNet of Zhou et al. 2017 (SfMLearner): ego-motion of N - 1 sources and explainability masks.

Architecture (every convolution but the prediction heads is followed by ReLU; batch norm only with
``batch_norm``, below):

* Input: ``concat(target, sources...)``, 3N channels, sources in the order of ``frame_ids`` without 0,
  normalised as ``(x - 0.5) / 0.5``.
* Trunk: ``conv1..conv5``, stride 2, channels 16, 32, 64, 128, 256, kernels 7, 5, 3, 3, 3 ("same" padding).
* Pose branch: ``conv6``, ``conv7`` (256 channels, 3x3, stride 2), then a 1x1 convolution to ``6 (N - 1)``
  channels, spatial mean, times 0.01. Each 6-vector is ``(tx, ty, tz, rx, ry, rz)``, converted with Euler
  angles ``R = Rx Ry Rz`` into the transform mapping target-camera points into that source's camera.
* Explainability branch (``explainability=True``): ``upconv5..upconv1`` from ``conv5``, transposed
  convolutions with stride 2 and channels 256, 128, 64, 32, 16; kernels 3, 3, 3, 5, 7 mirror the trunk's,
  padding ``(k - 1) / 2`` and output padding 1 so each exactly doubles; each output is cropped (top-left) to
  the size of the trunk feature one level up (the input for ``upconv1``). Mask heads after ``upconv4..upconv1``
  (1/8, 1/4, 1/2, 1 of the input) as the TF original's ``mask4..mask1``: convolutions with kernels 3, 3, 5, 7
  ("same" padding, no activation) to ``2 (N - 1)`` channels, two class logits ``(l_0, l_1)`` per source
  (channels ``2 i``, ``2 i + 1`` for source ``i``). The mask is the 2-class softmax's "explainable" class,
  ``softmax(l)_1 = sigmoid(l_1 - l_0)``, and the logit difference ``l_1 - l_0`` is returned too, so that the
  regulariser takes its log from logits (``losses.zhou.ExplainabilityRegularizer``). (The PyTorch port uses
  3x3 heads with one sigmoid channel per source instead.) The transposed convolutions' padding places their
  taps one output pixel from TF's ``SAME`` rule (which pads after the input only); not reproduced.

Weights are Xavier-uniform, biases zero (as in the PyTorch port).

With ``batch_norm=True`` (vid2depth's ``egomotion_net`` in ``nets.py``, whose ``use_bn`` defaults to True) every
trunk and pose convolution ``conv1..conv7`` (not the 1x1 prediction, not the explainability branch) loses its
bias and is followed, before its ReLU, by slim's ``batch_norm`` with its defaults: batch statistics in
training (biased variance), ``eps = 1e-3``, a learned shift ``beta`` and no scale ``gamma``, moving averages
with decay 0.999 (torch momentum 1e-3) used in ``eval()`` mode. The parameter count is that without batch
norm (each bias becomes a ``beta``).

The number of frames is derived from ``frame_ids`` (``N = len(frame_ids)``) rather than given separately, so
the network and the data can never disagree; use ``frame_ids = (0, -2, -1, 1, 2)`` for the 5-frame pose
experiments.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from plgin_train.geometry.pose import euler_pose_vec_to_transform
from plgin_train.networks.build import NETWORKS, PoseNet
from plgin_train.networks.init import xavier_init_

TRUNK_CHANNELS = (16, 32, 64, 128, 256)
TRUNK_KERNELS = (7, 5, 3, 3, 3)
POSE_CHANNELS = (256, 256)
#: Output channels and kernels of upconv5 .. upconv1.
UPCONV_CHANNELS = (256, 128, 64, 32, 16)
UPCONV_KERNELS = (3, 3, 3, 5, 7)
#: Kernels of the mask heads after upconv4 .. upconv1 (the TF original's mask4 .. mask1).
MASK_KERNELS = (3, 3, 5, 7)
#: Class logits per source in the mask heads (the TF original's 2-class softmax).
MASK_CLASSES = 2
#: Zhou et al. scale the raw pose outputs down so that training starts near the identity motion.
POSE_SCALE = 0.01
MASK_SCALES = (0, 1, 2, 3)


#: slim.batch_norm's defaults: epsilon 1e-3, moving-average decay 0.999 (torch's momentum is 1 - decay).
SLIM_BN_EPS = 1e-3
SLIM_BN_MOMENTUM = 1e-3


class SlimBatchNorm2d(nn.Module):
    """slim's default ``batch_norm``: ``(x - mean) / sqrt(var + 1e-3) + beta`` per channel, with no ``gamma``.

    Training uses the batch's mean and biased variance over (B, H, W); ``eval()`` the running averages, updated
    by torch's rule with momentum 1e-3 (decay 0.999).
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.norm = nn.BatchNorm2d(channels, eps=SLIM_BN_EPS, momentum=SLIM_BN_MOMENTUM, affine=False)
        self.beta = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x) + self.beta.view(1, -1, 1, 1)


def _conv_relu(
    in_channels: int, out_channels: int, kernel: int, stride: int, batch_norm: bool = False
) -> nn.Sequential:
    conv = nn.Conv2d(in_channels, out_channels, kernel, stride=stride, padding=(kernel - 1) // 2, bias=not batch_norm)
    if batch_norm:
        return nn.Sequential(conv, SlimBatchNorm2d(out_channels), nn.ReLU(inplace=True))
    return nn.Sequential(conv, nn.ReLU(inplace=True))


def _upconv_relu(in_channels: int, out_channels: int, kernel: int) -> nn.Sequential:
    """Stride-2 transposed convolution whose output is exactly twice its input size, then ReLU."""
    return nn.Sequential(
        nn.ConvTranspose2d(in_channels, out_channels, kernel, stride=2, padding=(kernel - 1) // 2, output_padding=1),
        nn.ReLU(inplace=True),
    )


def _validate_frame_ids(frame_ids: Sequence[int]) -> tuple[int, ...]:
    ids = tuple(frame_ids)
    if not all(isinstance(f, int) and not isinstance(f, bool) for f in ids):
        raise ValueError(f"posexpnet: frame_ids must be integers, got {ids}")
    if 0 not in ids:
        raise ValueError(f"posexpnet: frame_ids must contain the target frame 0, got {ids}")
    if len(set(ids)) != len(ids):
        raise ValueError(f"posexpnet: frame_ids must not repeat an id, got {ids}")
    if len(ids) < 2:
        raise ValueError(f"posexpnet: frame_ids needs at least one source besides 0, got {ids}")
    return ids


@NETWORKS.register("posexpnet")
class PoseExpNet(PoseNet):
    """Zhou et al.'s pose and explainability network (see the module docstring for the layer list).

    Args:
        explainability: build the explainability branch and return ``("exp_mask", f, s)`` masks.
        batch_norm: slim's batch norm after ``conv1..conv7`` (vid2depth's ego-motion network); default False
            (Zhou et al.).
        frame_ids: injected by the framework: 0 (target) and the source offsets; ``N = len(frame_ids)``.

    Attributes:
        frame_ids: the ids it was built for; ``source_ids`` the same without 0 (the input channel order).
        num_input_frames: ``N``, the frames of one forward pass (the model's check for pairwise networks).
        has_explainability: whether masks are predicted.
    """

    def __init__(
        self, *, explainability: bool = True, batch_norm: bool = False, frame_ids: Sequence[int] = (0, -1, 1)
    ) -> None:
        super().__init__()
        self.batch_norm = bool(batch_norm)
        self.frame_ids = _validate_frame_ids(frame_ids)
        self.source_ids = tuple(f for f in self.frame_ids if f != 0)
        self.num_input_frames = len(self.frame_ids)
        self.has_explainability = bool(explainability)
        num_sources = len(self.source_ids)

        self.trunk = nn.ModuleList()
        in_channels = 3 * self.num_input_frames
        for channels, kernel in zip(TRUNK_CHANNELS, TRUNK_KERNELS):
            self.trunk.append(_conv_relu(in_channels, channels, kernel, 2, self.batch_norm))
            in_channels = channels

        self.pose_convs = nn.Sequential(
            *(
                _conv_relu(c_in, c_out, 3, 2, self.batch_norm)
                for c_in, c_out in zip((in_channels,) + POSE_CHANNELS, POSE_CHANNELS)
            )
        )
        self.pose_pred = nn.Conv2d(POSE_CHANNELS[-1], 6 * num_sources, 1)

        self.upconvs = nn.ModuleList()
        self.mask_heads = nn.ModuleList()
        if self.has_explainability:
            for j, (channels, kernel) in enumerate(zip(UPCONV_CHANNELS, UPCONV_KERNELS)):
                self.upconvs.append(_upconv_relu(in_channels, channels, kernel))
                if j >= 1:
                    head_kernel = MASK_KERNELS[j - 1]
                    self.mask_heads.append(
                        nn.Conv2d(channels, MASK_CLASSES * num_sources, head_kernel, padding=(head_kernel - 1) // 2)
                    )
                in_channels = channels

        xavier_init_(self)

    def _trunk(self, frames: dict[int, torch.Tensor]) -> tuple[list[torch.Tensor], tuple[int, int]]:
        """Trunk features ``conv1..conv5`` of ``concat(target, sources)`` and the input size ``(H, W)``."""
        for f in self.frame_ids:
            if f not in frames:
                raise KeyError(f"posexpnet: frames has no image for frame id {f} (has {sorted(frames)})")
        images = [frames[0]] + [frames[f] for f in self.source_ids]
        shape = images[0].shape
        for f, image in zip((0,) + self.source_ids, images):
            if image.dim() != 4 or image.shape[1] != 3 or image.shape != shape:
                raise ValueError(
                    f"posexpnet: frames[{f}] must be (B, 3, H, W) like frames[0] {tuple(shape)}, "
                    f"got {tuple(image.shape)}"
                )
        x = (torch.cat(images, dim=1) - 0.5) / 0.5
        features: list[torch.Tensor] = []
        for conv in self.trunk:
            x = conv(x)
            features.append(x)
        return features, (shape[-2], shape[-1])

    def _transforms(self, conv5: torch.Tensor) -> torch.Tensor:
        """Target-to-source transforms (B, N - 1, 4, 4) from ``conv5: (B, 256, h, w)``."""
        vec = self.pose_pred(self.pose_convs(conv5)).mean(dim=(2, 3)) * POSE_SCALE
        return euler_pose_vec_to_transform(vec.view(vec.shape[0], len(self.source_ids), 6))

    def _motion_outputs(self, conv5: torch.Tensor) -> dict[tuple[str, int, int], torch.Tensor]:
        """``{("T", 0, f): (B, 4, 4)}`` for every source slot, from ``conv5``."""
        transforms = self._transforms(conv5)
        return {("T", 0, f): transforms[:, i] for i, f in enumerate(self.source_ids)}

    def _check_frame_ids(self, frame_ids: Sequence[int]) -> None:
        if sorted(frame_ids) != sorted(self.frame_ids):
            raise ValueError(f"posexpnet: built for frame_ids {self.frame_ids} but called with {tuple(frame_ids)}")

    def predict_motion(
        self, frames: dict[int, torch.Tensor], frame_ids: Sequence[int]
    ) -> dict[tuple[str, int, int], torch.Tensor]:
        """``forward``'s transforms without the explainability masks (the model's reverse-pose pass, which
        re-centres the snippet on a source and needs one transform of it; the mask branch costs ~3x the rest).

        Args:
            frames: ``{f: (B, 3, H, W)}`` in [0, 1] for every id of ``frame_ids``.
            frame_ids: the network's ``frame_ids`` (in any order).

        Returns:
            ``("T", 0, f)``: (B, 4, 4) mapping the points of the camera of ``frames[0]`` into that of
            ``frames[f]``, for every source slot ``f``.
        """
        self._check_frame_ids(frame_ids)
        features, _ = self._trunk(frames)
        return self._motion_outputs(features[-1])

    def forward(
        self, frames: dict[int, torch.Tensor], frame_ids: Sequence[int]
    ) -> dict[tuple[str, int, int], torch.Tensor]:
        """Predict ego-motion (and explainability masks).

        Args:
            frames: ``{f: (B, 3, H, W)}`` in [0, 1] for every id of ``frame_ids``; with explainability H and
                W must be multiples of 8 so every mask scale is exactly H / 2^s.
            frame_ids: the ids of this batch; must be the network's ``frame_ids`` (in any order), because
                the input channels are laid out for them.

        Returns:
            ``("T", 0, f)``: (B, 4, 4) mapping target-camera points into source camera ``f``, for every source;
            with explainability also ``("exp_mask", f, s)``: (B, 1, H / 2^s, W / 2^s) in (0, 1), s = 0..3, and
            ``("exp_logit", f, s)``, the same shape: the logit difference ``l_1 - l_0`` whose sigmoid is the mask.
        """
        self._check_frame_ids(frame_ids)
        features, (height, width) = self._trunk(frames)
        outputs = self._motion_outputs(features[-1])
        if not self.has_explainability:
            return outputs
        if height % 8 or width % 8:
            raise ValueError(
                f"posexpnet: with explainability, image height and width must be multiples of 8 (the coarsest "
                f"mask is at 1/8), got {height}x{width}"
            )
        # upconv5..upconv2 land on the sizes of conv4..conv1, upconv1 on the input size.
        sizes = [(feature.shape[-2], feature.shape[-1]) for feature in features[-2::-1]] + [(height, width)]
        x = features[-1]
        for j, (upconv, size) in enumerate(zip(self.upconvs, sizes)):
            x = upconv(x)[..., : size[0], : size[1]]
            if j >= 1:
                logits = self.mask_heads[j - 1](x)
                for i, f in enumerate(self.source_ids):
                    difference = logits[:, 2 * i + 1 : 2 * i + 2] - logits[:, 2 * i : 2 * i + 1]
                    outputs[("exp_logit", f, 4 - j)] = difference
                    outputs[("exp_mask", f, 4 - j)] = torch.sigmoid(difference)
        return outputs

    def predict_snippet(self, frames: list[torch.Tensor]) -> torch.Tensor:
        """Ego-motion of a whole snippet, for the pose (ATE) evaluator.

        The snippet is in temporal order and matches ``sorted(frame_ids)``: with Zhou's 5-frame protocol,
        ``frame_ids = (0, -2, -1, 1, 2)`` and ``frames = [I_{t-2}, I_{t-1}, I_t, I_{t+1}, I_{t+2}]``, the target
        being the middle frame ``I_t``.

        Args:
            frames: N images (B, 3, H, W) in [0, 1], ordered like ``sorted(frame_ids)``.

        Returns:
            (B, N - 1, 4, 4): entry ``k`` is ``T_{0 -> f_k}`` with ``f_k`` the k-th source in temporal order
            (for N = 5: ``f = -2, -1, 1, 2``, i.e. snippet positions 0, 1, 3, 4). It maps target-camera points
            into camera ``f_k``; its inverse is the pose of camera ``f_k`` in the target camera's coordinates
            (camera-to-target), which is what trajectories are built from. Masks are not computed.
        """
        ordered = sorted(self.frame_ids)
        if len(frames) != len(ordered):
            raise ValueError(
                f"posexpnet: predict_snippet expects {len(ordered)} frames (ordered like {ordered}), got {len(frames)}"
            )
        features, _ = self._trunk(dict(zip(ordered, frames)))
        transforms = self._transforms(features[-1])
        index = [self.source_ids.index(f) for f in ordered if f != 0]
        return transforms[:, index]
