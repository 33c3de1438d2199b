"""ResNet feature encoder of monodepth2, with optional ImageNet weights from a local torchvision checkpoint.

The encoder is torchvision's ResNet without its classification head (``avgpool`` and ``fc`` are dropped, so
the parameter count is that of the features only: 11,176,512 for ResNet18). It returns five feature maps

* ``f0 = relu(bn1(conv1(x)))``: stride 2, 64 channels;
* ``f1 = layer1(maxpool(f0))``: stride 4; ``f2 = layer2(f1)``: stride 8; ``f3 = layer3(f2)``: stride 16;
  ``f4 = layer4(f3)``: stride 32;

with channels ``[64, 64, 128, 256, 512]`` for ResNet18/34 and ``[64, 256, 512, 1024, 2048]`` for the
bottleneck ResNets (50/101/152).

**Input normalisation happens here**: ``forward`` takes images in [0, 1] and applies monodepth2's
``(x - 0.45) / 0.225`` (one scalar for all channels), so both the depth and the pose network get it.

``num_input_images = N > 1`` stacks N RGB images along channels: ``conv1`` takes ``3 N`` channels. With
pretrained weights its ImageNet kernel is tiled N times along the input channels and divided by N, so that N
identical images give the same first activation as one image through the original network.

ImageNet weights: ``pretrained: imagenet`` takes torchvision's ImageNet checkpoint (``IMAGENET1K_V1``, as
monodepth2's ``--weights_init pretrained`` does) from torchvision's cache, ``$TORCH_HOME/hub/checkpoints/``
(``~/.cache/torch/hub/checkpoints/`` by default), downloading it there on first use like torchvision's weights
API; with ``PLGIN_TRAIN_OFFLINE=1`` nothing is downloaded. Any other string is the path of a local torchvision
checkpoint (a ``state_dict`` saved with ``torch.save``, e.g. ``resnet18-f37072fd.pth``).

``norm="randomized_layer"`` replaces every batch norm by Gordon et al.'s ``RandomizedLayerNorm``
(``plgin_train.networks.layer_norm``). ImageNet weights then initialise its ``weight`` and ``bias`` (gamma and
beta) from the batch norms' and drop their running statistics, as Gordon et al. restore only trainable
variables from the ImageNet checkpoint.
"""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path

import torch
import torchvision
from torch import Tensor, nn

from plgin_train.networks.layer_norm import replace_batch_norms

#: monodepth2's input normalisation ``(x - mean) / std``, one scalar for every channel.
IMAGE_MEAN = 0.45
IMAGE_STD = 0.225

_RESNETS = {
    18: (torchvision.models.resnet18, torchvision.models.ResNet18_Weights),
    34: (torchvision.models.resnet34, torchvision.models.ResNet34_Weights),
    50: (torchvision.models.resnet50, torchvision.models.ResNet50_Weights),
    101: (torchvision.models.resnet101, torchvision.models.ResNet101_Weights),
    152: (torchvision.models.resnet152, torchvision.models.ResNet152_Weights),
}

#: Modules of torchvision's ResNet kept by the encoder, in forward order.
_FEATURE_MODULES = ("conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3", "layer4")

#: Normalisation layers of the encoder: torchvision's batch norm, or Gordon et al.'s randomised layer norm.
NORMS = ("batch", "randomized_layer")

#: Batch-norm buffers that a layer-norm encoder has no counterpart for.
_BATCH_NORM_BUFFERS = ("running_mean", "running_var", "num_batches_tracked")

#: How many mismatching keys an error message lists.
_LISTED_KEYS = 5


def imagenet_checkpoint_url(num_layers: int) -> str:
    """URL of torchvision's ImageNet checkpoint (IMAGENET1K_V1) for a ResNet depth; its basename is the file name."""
    return _RESNETS[num_layers][1].IMAGENET1K_V1.url


#: The ``pretrained`` value that selects torchvision's ImageNet weights through its cache.
IMAGENET = "imagenet"
#: Environment variable: when set to a non-empty value other than ``0``, ImageNet weights are never downloaded.
OFFLINE_ENV = "PLGIN_TRAIN_OFFLINE"
#: Seconds a download may wait for the server (per connection attempt and per read), so that a machine without
#: network fails in seconds rather than hanging.
DOWNLOAD_TIMEOUT = 30.0


def imagenet_weights_file(num_layers: int, progress: bool = True) -> Path:
    """Path of torchvision's ImageNet checkpoint for a ResNet depth in torchvision's cache, downloaded there first
    when it is absent (``torch.hub.get_dir()/checkpoints/<file>``, the file torchvision's weights API uses).

    Raises:
        FileNotFoundError: the file is not cached and cannot be downloaded (offline, or ``PLGIN_TRAIN_OFFLINE``);
            the message names the file, the cache folder and the URL.
    """
    url = imagenet_checkpoint_url(num_layers)
    name = url.rsplit("/", 1)[-1]
    cache = Path(torch.hub.get_dir()) / "checkpoints"
    path = cache / name
    if path.is_file():
        return path
    remedy = (
        f"put {name} (from {url}) into {cache} (TORCH_HOME moves that cache), or set model.depth.pretrained / "
        "model.pose.pretrained to a local file, or to null to train from scratch"
    )
    if os.environ.get(OFFLINE_ENV, "") not in ("", "0"):
        raise FileNotFoundError(
            f"ImageNet weights for ResNet{num_layers} are not in torchvision's cache and "
            f"{OFFLINE_ENV} forbids downloading: {remedy}"
        )
    previous = socket.getdefaulttimeout()
    try:
        cache.mkdir(parents=True, exist_ok=True)
        socket.setdefaulttimeout(DOWNLOAD_TIMEOUT)
        print(f"downloading ImageNet weights for ResNet{num_layers} into {path}", file=sys.stderr, flush=True)
        torch.hub.download_url_to_file(url, str(path), progress=progress)
    except (OSError, ValueError) as error:  # URLError and socket timeouts are OSErrors
        lines = str(getattr(error, "reason", error)).strip().splitlines()
        reason = lines[0] if lines else type(error).__name__
        raise FileNotFoundError(
            f"ImageNet weights for ResNet{num_layers} could not be downloaded ({reason}): {remedy}"
        ) from None
    finally:
        socket.setdefaulttimeout(previous)
    return path


def normalize_image(image: Tensor) -> Tensor:
    """monodepth2's network-input normalisation ``(x - 0.45) / 0.225`` of images in [0, 1]."""
    return (image - IMAGE_MEAN) / IMAGE_STD


class ResnetEncoder(nn.Module):
    """ResNet feature pyramid ``[f0, f1, f2, f3, f4]`` (see the module docstring).

    Args:
        num_layers: ResNet depth, one of 18, 34, 50, 101, 152.
        num_input_images: number N of RGB images stacked along channels (``conv1`` takes 3 N channels).
        pretrained: ``imagenet`` (torchvision's ImageNet checkpoint for this depth through its cache, see the
            module docstring), the path of a local torchvision checkpoint, or None for random initialisation
            (torchvision's).
        norm: ``batch`` or ``randomized_layer`` (see the module docstring).

    Attributes:
        num_ch_enc: channels of ``f0 .. f4``.
    """

    def __init__(
        self, num_layers: int = 18, num_input_images: int = 1, pretrained: str | None = None, norm: str = "batch"
    ) -> None:
        super().__init__()
        if norm not in NORMS:
            raise ValueError(f"norm must be one of {', '.join(NORMS)}, got '{norm}'")
        if num_layers not in _RESNETS:
            raise ValueError(f"num_layers must be one of {sorted(_RESNETS)}, got {num_layers}")
        if num_input_images < 1:
            raise ValueError(f"num_input_images must be at least 1, got {num_input_images}")
        self.num_layers = num_layers
        self.num_input_images = num_input_images
        resnet = _RESNETS[num_layers][0](weights=None)
        if num_input_images > 1:
            resnet.conv1 = nn.Conv2d(3 * num_input_images, 64, kernel_size=7, stride=2, padding=3, bias=False)
            nn.init.kaiming_normal_(resnet.conv1.weight, mode="fan_out", nonlinearity="relu")
        for name in _FEATURE_MODULES:
            setattr(self, name, getattr(resnet, name))
        self.norm = norm
        if norm == "randomized_layer":
            replace_batch_norms(self)
        expansion = 4 if num_layers >= 50 else 1
        self.num_ch_enc = [64, 64 * expansion, 128 * expansion, 256 * expansion, 512 * expansion]
        if pretrained == IMAGENET:
            self.load_imagenet(imagenet_weights_file(num_layers))
        elif pretrained is not None:
            self.load_imagenet(pretrained)

    def load_imagenet(self, path: str | Path) -> None:
        """Initialise from a torchvision ImageNet ``state_dict`` file (``fc.*`` entries are ignored).

        Raises:
            FileNotFoundError: the file does not exist.
            ValueError: the file is not a state_dict, or its keys or shapes are not those of this ResNet.
        """
        path = Path(path).expanduser()
        url = imagenet_checkpoint_url(self.num_layers)
        if not path.is_file():
            raise FileNotFoundError(
                f"ImageNet weights for ResNet{self.num_layers} not found at '{path}': give the path of torchvision's "
                f"checkpoint {url.rsplit('/', 1)[-1]}, or set pretrained to 'imagenet' (torchvision's cache, "
                "downloaded on first use) or null (from scratch)"
            )
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:
            raise ValueError(f"'{path}' is not a readable torch checkpoint: {error}") from error
        if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
            raise ValueError(
                f"'{path}' does not hold a state_dict (a dict of tensors as in torchvision's {url.rsplit('/', 1)[-1]})"
            )
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        if self.norm == "randomized_layer":
            state = {k: v for k, v in state.items() if k.rsplit(".", 1)[-1] not in _BATCH_NORM_BUFFERS}
        n = self.num_input_images
        if n > 1 and "conv1.weight" in state:
            state["conv1.weight"] = torch.cat([state["conv1.weight"]] * n, dim=1) / n

        own = self.state_dict()
        # Old torchvision checkpoints predate BatchNorm's num_batches_tracked buffer; the fresh value is kept.
        missing = [k for k in own if k not in state and not k.endswith("num_batches_tracked")]
        unexpected = [k for k in state if k not in own]
        wrong_shape = [
            f"{k} {tuple(state[k].shape)} in the file vs {tuple(own[k].shape)}"
            for k in own
            if k in state and state[k].shape != own[k].shape
        ]
        if missing or unexpected or wrong_shape:
            listed = (("missing keys", missing), ("unexpected keys", unexpected), ("wrong shapes", wrong_shape))
            problems = [
                f"{label}: {', '.join(keys[:_LISTED_KEYS])}{' ...' if len(keys) > _LISTED_KEYS else ''}"
                for label, keys in listed
                if keys
            ]
            raise ValueError(
                f"'{path}' does not match a ResNet{self.num_layers} encoder (expected torchvision's "
                f"{url.rsplit('/', 1)[-1]}): " + "; ".join(problems)
            )
        self.load_state_dict({**own, **state})

    def forward(self, image: Tensor) -> list[Tensor]:
        """Feature pyramid of an image stack.

        Args:
            image: (B, 3 N, H, W) images in [0, 1] (normalised here).

        Returns:
            ``[f0, f1, f2, f3, f4]``; ``f_i`` is (B, num_ch_enc[i], H / 2^(i+1), W / 2^(i+1)) for H, W
            multiples of 32.
        """
        expected = 3 * self.num_input_images
        if image.dim() != 4 or image.shape[1] != expected:
            raise ValueError(f"ResnetEncoder expects images of shape (B, {expected}, H, W), got {tuple(image.shape)}")
        f0 = self.relu(self.bn1(self.conv1(normalize_image(image))))
        f1 = self.layer1(self.maxpool(f0))
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        f4 = self.layer4(f3)
        return [f0, f1, f2, f3, f4]
