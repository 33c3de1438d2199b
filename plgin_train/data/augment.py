"""Augmentation of multi-frame samples and the matching updates of the camera intrinsics.

Every random draw uses torch's RNG (the global one unless a ``torch.Generator`` is passed), so the trainer's
seed makes a run reproducible and each DataLoader worker, which torch seeds differently, draws its own.
The draws are separated from their application (``sample_*`` returns plain parameters, ``apply_*`` /
the intrinsics functions are deterministic) so that one draw is applied identically to every frame and
pyramid scale of a sample, and so that tests can apply explicit parameters.

Colour augmentation styles (``JitterStyle``), each as its reference's reader does it
-------------------------------------------------------------------------------
* ``"monodepth2"``: torchvision's ``ColorJitter`` (brightness, contrast, saturation 0.8-1.2, hue +-0.1, in a
  random order) with p = 0.5, on the network inputs only (``color_aug``); the losses see un-jittered images.
* ``"vid2depth"`` (``reader.py``'s ``augment_image_colorspace``, from monodepth): always applied,
  ``clip(x ** gamma * brightness * colour_c, 0, 1)`` with gamma in [0.8, 1.2], brightness in [0.5, 2.0] and one
  factor per RGB channel in [0.8, 1.2].
* ``"gordon"`` (depth_from_video_in_the_wild ``reader.py``): four steps in this fixed order, each applied with
  p = 0.5 independently: brightness ``x + delta``, delta in [-0.1, 0.1]; contrast ``(x - m_c) f + m_c``,
  f in [0.85, 1.15], ``m_c`` the channel's mean over the whole sample (the reader adjusts the strip of all
  frames at once); saturation: HSV saturation times f in [0.85, 1.15], clipped to 1; hue: HSV hue shifted by
  delta in [-0.1, 0.1] turns; then one clip to [0, 1].

vid2depth and Gordon et al. augment the one image stack that feeds both the networks and the losses, so in
those styles the jittered images replace ``color`` as well as ``color_aug`` (``jitters_loss_images``).

Pixel-coordinate conventions of the intrinsics (``IntrinsicsConvention``)
-----------------------------------------------------------------------
An image of width ``W`` resized to ``W' = r W`` with an area-consistent filter (bilinear with
``align_corners=False``, antialiased) maps the continuous coordinate ``x`` of the *corner* convention (pixel
``i`` covers ``[i, i + 1)``) to ``r x``. In the *centre* convention (pixel ``i`` centred at ``x = i``, which is
how the geometry code back-projects pixel grids) the same map reads ``x' = (x + 0.5) r - 0.5``.

* ``"monodepth2"``: K is scaled by plain multiplication (``fx' = r fx``, ``cx' = r cx``) and a horizontal
  flip mirrors ``cx -> W - cx``. This is exact in the corner convention, but the KITTI calibration and the
  geometry code use the centre convention, in which it puts the principal point ``0.5 (1 - r)`` pixels too
  far right/down after a resize by ``r`` (0.24 px for 1242 -> 640, 0.47 px at scale 3) and, on flipped
  images, ``0.5 (1 + r)`` pixels too far right. Default, because the published monodepth2 numbers were
  trained with it (with one fixed K whose ``cx = W / 2`` hides the flip term).
* ``"pixel_centre"``: ``cx' = (cx + 0.5) r - 0.5`` (same for ``cy``; focal lengths ``r f``) and a flip
  mirrors ``cx -> W - 1 - cx``: exact for integer pixel centres.

Cropping shifts the principal point by the crop offset in both conventions.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import torch
import torch.nn.functional as F
import torchvision.transforms.v2.functional as TF

IntrinsicsConvention = Literal["monodepth2", "pixel_centre"]
CONVENTIONS: tuple[str, ...] = ("monodepth2", "pixel_centre")
JitterStyle = Literal["monodepth2", "vid2depth", "gordon"]
JITTER_STYLES: tuple[str, ...] = ("monodepth2", "vid2depth", "gordon")

#: monodepth2's colour-jitter ranges.
BRIGHTNESS = (0.8, 1.2)
CONTRAST = (0.8, 1.2)
SATURATION = (0.8, 1.2)
HUE = (-0.1, 0.1)

#: vid2depth's colour-augmentation ranges (reader.py).
VID2DEPTH_GAMMA = (0.8, 1.2)
VID2DEPTH_BRIGHTNESS = (0.5, 2.0)
VID2DEPTH_CHANNEL = (0.8, 1.2)

#: Gordon et al.'s ranges (depth_from_video_in_the_wild reader.py) and the probability of each step.
GORDON_BRIGHTNESS_DELTA = 0.1
GORDON_CONTRAST = (0.85, 1.15)
GORDON_SATURATION = (0.85, 1.15)
GORDON_HUE_DELTA = 0.1
GORDON_STEP_PROBABILITY = 0.5


def check_jitter_style(style: str) -> None:
    """Raise ValueError unless ``style`` is one of ``JITTER_STYLES``."""
    if style not in JITTER_STYLES:
        raise ValueError(f"unknown jitter_style '{style}' (expected one of {', '.join(JITTER_STYLES)})")


def check_convention(convention: str) -> None:
    """Raise ValueError unless ``convention`` is one of ``CONVENTIONS``."""
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown intrinsics_convention '{convention}' (expected one of {', '.join(CONVENTIONS)})")


# --------------------------------------------------------------------------------------------------- intrinsics


def scale_intrinsics(K: torch.Tensor, scale_x: float, scale_y: float, convention: IntrinsicsConvention) -> torch.Tensor:
    """Intrinsics of an image resized by ``scale_x`` horizontally and ``scale_y`` vertically.

    Args:
        K: (..., 3, 3) or (..., 4, 4) pixel intrinsics of the original image.
        scale_x: new width / old width.
        scale_y: new height / old height.
        convention: see the module docstring.

    Returns:
        A new tensor of K's shape: rows 0 and 1 scaled, the principal point moved per ``convention``.
    """
    check_convention(convention)
    out = K.clone()
    out[..., 0, :3] = K[..., 0, :3] * scale_x
    out[..., 1, :3] = K[..., 1, :3] * scale_y
    if convention == "pixel_centre":
        out[..., 0, 2] += 0.5 * scale_x - 0.5
        out[..., 1, 2] += 0.5 * scale_y - 0.5
    return out


def crop_intrinsics(K: torch.Tensor, top: int, left: int) -> torch.Tensor:
    """Intrinsics of the crop whose pixel (0, 0) is pixel (``top``, ``left``) of the image of ``K``.

    Args:
        K: (..., 3, 3) or (..., 4, 4).
    """
    out = K.clone()
    out[..., 0, 2] = K[..., 0, 2] - left
    out[..., 1, 2] = K[..., 1, 2] - top
    return out


def flip_intrinsics(K: torch.Tensor, width: int, convention: IntrinsicsConvention) -> torch.Tensor:
    """Intrinsics of the horizontally mirrored image of width ``width``.

    Mirroring ``u -> W - u`` (``W - 1 - u`` for pixel centres) of ``u = fx X/Z + s Y/Z + cx`` is the same as
    imaging the mirrored scene ``X -> -X`` with ``cx -> W - cx`` and the skew ``s`` negated; the focal length
    stays positive.

    Args:
        K: (..., 3, 3) or (..., 4, 4).
        width: image width in pixels.
        convention: see the module docstring.
    """
    check_convention(convention)
    out = K.clone()
    edge = width if convention == "monodepth2" else width - 1
    out[..., 0, 2] = edge - K[..., 0, 2]
    out[..., 0, 1] = -K[..., 0, 1]
    return out


def mirror_pose(pose: torch.Tensor) -> torch.Tensor:
    """A camera pose expressed in the mirrored world of a horizontally flipped sequence.

    With ``S = diag(-1, 1, 1, 1)`` mirroring camera coordinates, a pose ``P`` (camera f -> reference
    coordinates) becomes ``S P S``.

    Args:
        pose: (..., 4, 4).
    """
    sign = torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=pose.dtype, device=pose.device)
    return pose * sign[:, None] * sign[None, :]


# ------------------------------------------------------------------------------------------------------- images


def resize_image(image: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Antialiased bilinear resize (``align_corners=False``; a triangle filter widened by the scale factor
    when downsampling, like PIL's BILINEAR), returning the input unchanged when the size already matches.

    Args:
        image: (C, H, W) or (N, C, H, W) float.

    Returns:
        (C, height, width) or (N, C, height, width).
    """
    if image.shape[-2:] == (height, width):
        return image
    batched = image if image.dim() == 4 else image[None]
    out = F.interpolate(batched, size=(height, width), mode="bilinear", align_corners=False, antialias=True)
    return out if image.dim() == 4 else out[0]


@dataclass(frozen=True)
class ColorJitterParams:
    """One draw of colour-jitter factors, applied in ``order`` (indices into brightness, contrast,
    saturation, hue), like torchvision's ``ColorJitter`` (monodepth2's augmentation)."""

    brightness: float
    contrast: float
    saturation: float
    hue: float
    order: tuple[int, ...] = (0, 1, 2, 3)

    #: monodepth2 jitters the network inputs only.
    jitters_loss_images = False


def _uniform(low: float, high: float, generator: torch.Generator | None) -> float:
    return float(torch.empty(()).uniform_(low, high, generator=generator))


def sample_color_jitter(
    brightness: tuple[float, float] = BRIGHTNESS,
    contrast: tuple[float, float] = CONTRAST,
    saturation: tuple[float, float] = SATURATION,
    hue: tuple[float, float] = HUE,
    generator: torch.Generator | None = None,
) -> ColorJitterParams:
    """Draw jitter factors uniformly from the ranges and a random order of the four operations."""
    order = tuple(int(i) for i in torch.randperm(4, generator=generator))
    return ColorJitterParams(
        brightness=_uniform(*brightness, generator),
        contrast=_uniform(*contrast, generator),
        saturation=_uniform(*saturation, generator),
        hue=_uniform(*hue, generator),
        order=order,
    )


def _apply_monodepth2_jitter(image: torch.Tensor, params: ColorJitterParams) -> torch.Tensor:
    """Jitter RGB images in [0, 1] like torchvision's ``ColorJitter`` (see ``apply_color_jitter``)."""
    operations = (
        lambda x: TF.adjust_brightness(x, params.brightness),
        lambda x: TF.adjust_contrast(x, params.contrast),
        lambda x: TF.adjust_saturation(x, params.saturation),
        lambda x: TF.adjust_hue(x, params.hue),
    )
    for index in params.order:
        image = operations[index](image)
    return image


# ------------------------------------------------------------------- monodepth2's jitter, batched on the device
#
# The trainer jitters the network inputs after the transfer to the training device (``jitter_color_aug``):
# the dataset's workers draw each sample's parameters as today and ship them as tensors
# (``color_jitter_tensors``), and one batched pass per step applies them. Only scale 0 is jittered there, the
# one scale whose ``color_aug`` the networks read; the losses read ``color``.

#: Item keys of the deferred jitter parameters: (4,) float32 factors (brightness, contrast, saturation, hue),
#: (4,) int64 order of the operations, () bool whether the sample is jittered at all.
JITTER_FACTORS, JITTER_ORDER, JITTER_APPLIED = "color_jitter_factors", "color_jitter_order", "color_jitter_applied"


def color_jitter_tensors(params: ColorJitterParams | None) -> dict[str, torch.Tensor]:
    """A sample's monodepth2 jitter draw as the item tensors above (``None``: not jittered, identity factors)."""
    if params is None:
        factors, order, applied = (1.0, 1.0, 1.0, 0.0), (0, 1, 2, 3), False
    else:
        factors, order = (params.brightness, params.contrast, params.saturation, params.hue), params.order
        applied = True
    return {
        JITTER_FACTORS: torch.tensor(factors, dtype=torch.float32),
        JITTER_ORDER: torch.tensor(order, dtype=torch.int64),
        JITTER_APPLIED: torch.tensor(applied),
    }


def _grey(image: torch.Tensor) -> torch.Tensor:
    """ITU-R 601 luma ``0.2989 R + 0.587 G + 0.114 B`` of (..., 3, H, W) RGB, as (..., 1, H, W)."""
    return 0.2989 * image[..., 0:1, :, :] + 0.587 * image[..., 1:2, :, :] + 0.114 * image[..., 2:3, :, :]


def _rotate_hue(image: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Shift the HSV hue of (..., 3, H, W) RGB pixels in [0, 1] by ``shift`` turns (broadcast to (..., 1, 1, 1)).

    From the HSV definitions: ``V = max``, chroma ``C = max - min``, ``S = C / V``; the hue in sixths of a turn
    is ``(G - B) / C`` (mod 6) where R is the maximum, ``2 + (B - R) / C`` where G is, ``4 + (R - G) / C``
    otherwise (grey pixels, C = 0, keep hue 0). Back: with ``h6 = 6 H``, each channel is
    ``V - V S clamp(min(k, 4 - k), 0, 1)`` for ``k = (n + h6) mod 6`` and n = 5, 3, 1 for R, G, B.
    """
    r, g, b = image[..., 0:1, :, :], image[..., 1:2, :, :], image[..., 2:3, :, :]
    value = image.amax(dim=-3, keepdim=True)
    chroma = value - image.amin(dim=-3, keepdim=True)
    grey = chroma == 0
    safe = torch.where(grey, torch.ones_like(chroma), chroma)
    sixths = torch.where(
        value == r,
        torch.remainder((g - b) / safe, 6.0),
        torch.where(value == g, 2.0 + (b - r) / safe, 4.0 + (r - g) / safe),
    )
    sixths = torch.where(grey, torch.zeros_like(sixths), sixths)
    saturation = chroma / torch.where(value == 0, torch.ones_like(value), value)
    h6 = torch.remainder(sixths + 6.0 * shift, 6.0)
    channels = []
    for n in (5.0, 3.0, 1.0):
        k = torch.remainder(n + h6, 6.0)
        channels.append(value - value * saturation * torch.minimum(k, 4.0 - k).clamp(0.0, 1.0))
    return torch.cat(channels, dim=-3)


def jitter_color_aug(
    images: torch.Tensor, factors: torch.Tensor, order: torch.Tensor, applied: torch.Tensor, batched: bool | None = None
) -> torch.Tensor:
    """monodepth2's colour jitter of a batch, each sample with its own draw, on the images' device.

    The operations of ``apply_color_jitter`` with ``ColorJitterParams`` (torchvision's ``ColorJitter``):
    brightness ``b x``; contrast ``c x + (1 - c) mean(grey)`` (one mean per image); saturation
    ``s x + (1 - s) grey``; hue rotation; each clamped to [0, 1], in the sample's order.

    Batched (the default off the CPU), without a host sync: the cheap operations run on the whole batch with the
    identity parameter (``b = c = s = 1``, exact) for the samples whose operation at that position is another
    one, first for the positions before each sample's hue rotation, then the hue rotation once (by
    ``_rotate_hue``, from the HSV formulas), then the positions after it; un-jittered samples are returned
    unchanged. On the CPU, where reading the parameters costs nothing, the jittered samples are done one by one
    with torchvision's operations (``apply_color_jitter``), which is less work.

    Args:
        images: (B, N, 3, H, W) or (B, 3, H, W) RGB in [0, 1] (N frames of a sample share its draw).
        factors: (B, 4) brightness, contrast, saturation, hue.
        order: (B, 4) int64 permutation of 0..3 (0 brightness, 1 contrast, 2 saturation, 3 hue).
        applied: (B,) bool.
        batched: force the batched (True) or the per-sample (False) computation; None: batched off the CPU.

    Returns:
        Same shape and dtype as ``images``.
    """
    if batched is None:
        batched = images.device.type != "cpu"
    if not batched:
        out = images.clone()
        for i in applied.nonzero().flatten().tolist():
            b, c, s, h = factors[i].tolist()
            params = ColorJitterParams(brightness=b, contrast=c, saturation=s, hue=h, order=tuple(order[i].tolist()))
            out[i] = apply_color_jitter(images[i], params)
        return out
    view = (-1,) + (1,) * (images.dim() - 1)
    factors = factors.to(images.dtype)
    hue_at = (order == 3).to(torch.int64).argmax(dim=1)  # (B,) the position of each sample's hue rotation

    def cheap(x: torch.Tensor, position: int, active: torch.Tensor) -> torch.Tensor:
        op = order[:, position]

        def factor(index: int) -> torch.Tensor:
            chosen = active & (op == index)
            return torch.where(chosen, factors[:, index], torch.ones_like(factors[:, index])).view(view)

        b, c, s = factor(0), factor(1), factor(2)
        x = (x * b).clamp(0.0, 1.0)
        mean = _grey(x).mean(dim=(-3, -2, -1), keepdim=True)
        x = (c * x + (1.0 - c) * mean).clamp(0.0, 1.0)
        return (s * x + (1.0 - s) * _grey(x)).clamp(0.0, 1.0)

    x = images
    for position in range(3):  # before the hue rotation (which is at position 1..3 for these)
        x = cheap(x, position, position < hue_at)
    x = _rotate_hue(x, factors[:, 3].view(view))
    for position in range(1, 4):  # after it
        x = cheap(x, position, position > hue_at)
    return torch.where(applied.view(view), x, images)


@dataclass(frozen=True)
class Vid2DepthColorParams:
    """One draw of vid2depth's colour augmentation: ``clip(x ** gamma * brightness * channel_c, 0, 1)``."""

    gamma: float
    brightness: float
    channel: tuple[float, float, float]

    #: vid2depth's reader augments the stack the losses also read.
    jitters_loss_images = True


def sample_vid2depth_color(generator: torch.Generator | None = None) -> Vid2DepthColorParams:
    """Draw gamma, brightness, then the three channel factors, uniformly from vid2depth's ranges."""
    gamma = _uniform(*VID2DEPTH_GAMMA, generator)
    brightness = _uniform(*VID2DEPTH_BRIGHTNESS, generator)
    channel = (
        _uniform(*VID2DEPTH_CHANNEL, generator),
        _uniform(*VID2DEPTH_CHANNEL, generator),
        _uniform(*VID2DEPTH_CHANNEL, generator),
    )
    return Vid2DepthColorParams(gamma=gamma, brightness=brightness, channel=channel)


def _apply_vid2depth_color(image: torch.Tensor, params: Vid2DepthColorParams) -> torch.Tensor:
    """vid2depth's colour augmentation of (3, H, W) or (N, 3, H, W) RGB images."""
    channel = torch.tensor(params.channel, dtype=image.dtype, device=image.device).reshape(3, 1, 1)
    return (image.pow(params.gamma) * params.brightness * channel).clamp(0.0, 1.0)


@dataclass(frozen=True)
class GordonColorParams:
    """One draw of Gordon et al.'s colour augmentation; None = that step was not applied (p = 0.5 each)."""

    brightness_delta: float | None
    contrast: float | None
    saturation: float | None
    hue_delta: float | None

    #: Gordon et al.'s reader augments the stack the losses also read.
    jitters_loss_images = True


def sample_gordon_color(generator: torch.Generator | None = None) -> GordonColorParams:
    """For brightness, contrast, saturation, hue in turn: a coin with p = 0.5, then the factor if applied."""

    def step(low: float, high: float) -> float | None:
        applied = float(torch.rand((), generator=generator)) < GORDON_STEP_PROBABILITY
        return _uniform(low, high, generator) if applied else None

    return GordonColorParams(
        brightness_delta=step(-GORDON_BRIGHTNESS_DELTA, GORDON_BRIGHTNESS_DELTA),
        contrast=step(*GORDON_CONTRAST),
        saturation=step(*GORDON_SATURATION),
        hue_delta=step(-GORDON_HUE_DELTA, GORDON_HUE_DELTA),
    )


def scale_hsv_saturation(image: torch.Tensor, factor: float) -> torch.Tensor:
    """Multiply the HSV saturation of RGB pixels by ``factor`` (clipped to 1), keeping hue and value.

    In HSV every channel is ``c = V (1 - S k_c)`` with ``V = max_c`` and ``k_c`` a function of the hue only,
    so the new channel is ``V - (V - c) S' / S`` with ``S = (V - min_c) / V`` and ``S' = min(S factor, 1)``;
    grey pixels (``S = 0``) are unchanged. This is TF's ``adjust_saturation`` without the HSV round trip.

    Args:
        image: (..., 3, H, W) RGB.
    """
    value = image.amax(dim=-3, keepdim=True)
    chroma = value - image.amin(dim=-3, keepdim=True)
    saturation = chroma / value.clamp_min(1e-12)
    ratio = torch.where(saturation > 0, (saturation * factor).clamp_max(1.0) / saturation.clamp_min(1e-12), 1.0)
    return value - (value - image) * ratio


def _apply_gordon_color(image: torch.Tensor, params: GordonColorParams) -> torch.Tensor:
    """Gordon et al.'s colour augmentation of (3, H, W) or (N, 3, H, W) RGB images (one sample's frames)."""
    # Intermediate values are not clipped (TF's random_brightness and adjust_contrast do not clip); one clip
    # at the end, as the reader does.
    if params.brightness_delta is not None:
        image = image + params.brightness_delta
    if params.contrast is not None:
        frames = image if image.dim() == 4 else image[None]
        mean = frames.mean(dim=(0, 2, 3), keepdim=True)
        image = ((frames - mean) * params.contrast + mean).reshape(image.shape)
    if params.saturation is not None:
        image = scale_hsv_saturation(image, params.saturation)
    if params.hue_delta is not None:
        image = TF.adjust_hue(image.clamp(0.0, 1.0), params.hue_delta)
    return image.clamp(0.0, 1.0)


JitterParams = ColorJitterParams | Vid2DepthColorParams | GordonColorParams


def apply_color_jitter(image: torch.Tensor, params: JitterParams) -> torch.Tensor:
    """Colour-augment RGB images in [0, 1] with one draw of any style (see the module docstring).

    monodepth2 (``ColorJitterParams``): brightness multiplies; contrast blends with the image's mean grey
    level (one mean per image); saturation blends with the per-pixel grey level (ITU-R 601 luma,
    ``0.2989 R + 0.587 G + 0.114 B``); hue rotates the HSV hue by ``hue`` turns; each step clamps to [0, 1].
    vid2depth and Gordon et al.: the formulas of their parameter classes. Gordon's contrast mean is taken
    over all N images together (the frames of one sample), as its reader adjusts them as one strip.

    Args:
        image: (3, H, W) or (N, 3, H, W) float in [0, 1]; with N images each gets the same factors.

    Returns:
        Same shape and dtype.
    """
    if isinstance(params, Vid2DepthColorParams):
        return _apply_vid2depth_color(image, params)
    if isinstance(params, GordonColorParams):
        return _apply_gordon_color(image, params)
    return _apply_monodepth2_jitter(image, params)


@dataclass(frozen=True)
class ScaleCrop:
    """Zhou et al.'s augmentation: resize to ``(up_height, up_width)``, then crop ``(height, width)`` at
    (``top``, ``left``)."""

    up_height: int
    up_width: int
    top: int
    left: int
    height: int
    width: int


def sample_scale_crop(height: int, width: int, max_extra: float, generator: torch.Generator | None = None) -> ScaleCrop:
    """Draw Zhou et al.'s scale-crop: factors ``f_x`` then ``f_y``, each uniform in [1, 1 + max_extra] and
    independent (both references draw the two axes separately), then a uniform crop offset (row, column).

    The upscaled size is ``round(f_y * height) x round(f_x * width)`` and the intrinsics follow those actual
    sizes. The references truncate the size (``int``) and scale K by the drawn factors, which differ from the
    actual size ratio by up to one pixel over the image (< 1/height relative); here K matches the image.
    """
    if max_extra < 0:
        raise ValueError(f"scale_crop must be >= 0, got {max_extra}")
    factor_x = 1.0 + _uniform(0.0, max_extra, generator)
    factor_y = 1.0 + _uniform(0.0, max_extra, generator)
    up_height, up_width = round(height * factor_y), round(width * factor_x)
    top = int(torch.randint(0, up_height - height + 1, (), generator=generator))
    left = int(torch.randint(0, up_width - width + 1, (), generator=generator))
    return ScaleCrop(up_height, up_width, top, left, height, width)


#: When the scale-crop is drawn: ``batch`` (Zhou et al.'s ``data_loader.py``: one draw after batching, shared
#: by every sample of the batch) or ``sample`` (vid2depth's ``reader.py``: one draw per sample, before batching).
SCALE_CROP_DRAWS = ("batch", "sample")


def redraw_scale_crop(augmentation: Augmentation, max_extra: float, generator: torch.Generator) -> Augmentation:
    """``augmentation`` with its scale-crop replaced by one drawn from ``generator`` (same output size).

    The trainer seeds ``generator`` per batch, so every sample of a batch gets the same scale-crop (the
    ``batch`` draw) while its other draws stay per sample. An augmentation without a scale-crop is returned
    unchanged.
    """
    crop = augmentation.scale_crop
    if crop is None:
        return augmentation
    return replace(augmentation, scale_crop=sample_scale_crop(crop.height, crop.width, max_extra, generator))


def apply_scale_crop(image: torch.Tensor, crop: ScaleCrop) -> torch.Tensor:
    """Resize ``image`` (C, H0, W0) to the upscaled size, then crop: (C, crop.height, crop.width)."""
    up = resize_image(image, crop.up_height, crop.up_width)
    return up[..., crop.top : crop.top + crop.height, crop.left : crop.left + crop.width]


@dataclass(frozen=True)
class Augmentation:
    """The augmentation of one sample; ``Augmentation()`` is none (evaluation)."""

    flip: bool = False
    jitter: JitterParams | None = None
    scale_crop: ScaleCrop | None = None


def sample_augmentation(
    height: int,
    width: int,
    *,
    flip: bool,
    color_jitter: bool,
    scale_crop: float,
    jitter_style: JitterStyle = "monodepth2",
    flip_probability: float = 0.5,
    jitter_probability: float = 0.5,
    generator: torch.Generator | None = None,
) -> Augmentation:
    """Draw a sample's augmentation: flip (p = 0.5), then the colour draw, then scale-crop.

    Args:
        height, width: training size.
        flip: allow horizontal flips.
        color_jitter: allow colour augmentation.
        scale_crop: maximal extra scale of Zhou's scale-crop; 0 disables it.
        jitter_style: ``monodepth2`` (jitter with p = ``jitter_probability``), ``vid2depth`` (always) or
            ``gordon`` (each of its four steps with p = 0.5); see the module docstring.
    """
    check_jitter_style(jitter_style)
    do_flip = flip and float(torch.rand((), generator=generator)) < flip_probability
    jitter: JitterParams | None = None
    if color_jitter and jitter_style == "vid2depth":
        jitter = sample_vid2depth_color(generator)
    elif color_jitter and jitter_style == "gordon":
        jitter = sample_gordon_color(generator)
    elif color_jitter and float(torch.rand((), generator=generator)) < jitter_probability:
        jitter = sample_color_jitter(generator=generator)
    crop = sample_scale_crop(height, width, scale_crop, generator) if scale_crop > 0 else None
    return Augmentation(flip=do_flip, jitter=jitter, scale_crop=crop)
