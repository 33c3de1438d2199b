"""Geometry in full precision whatever the caller's autocast state.

Under ``torch.autocast`` a matmul runs in the autocast dtype: with bfloat16 the 8-bit mantissa of a projected
pixel coordinate near ``u = 600`` is worth 2-4 px, and a 3-D point at 80 m is rounded to about 0.3 m. The
functions of ``plgin_train.geometry`` are therefore decorated with :func:`float32_geometry`: half-precision
tensor arguments are promoted to float32 and the body runs with autocast disabled, so a back-projection,
rigid transform, projection or warp gives the same numbers inside and outside a mixed-precision region.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import torch

_HALF = (torch.float16, torch.bfloat16)

F = TypeVar("F", bound=Callable[..., Any])


def _promote(value: Any) -> Any:
    if torch.is_tensor(value) and value.dtype in _HALF:
        return value.float()
    return value


def float32_geometry(function: F) -> F:
    """Decorator: promote half-precision tensor arguments to float32 and run ``function`` without autocast.

    Outside autocast, and with float32 or float64 inputs, it only checks the autocast flag of the inputs' device
    (no copy, no extra kernel).
    """

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        args = tuple(_promote(a) for a in args)
        kwargs = {k: _promote(v) for k, v in kwargs.items()}
        device = next((a.device.type for a in (*args, *kwargs.values()) if torch.is_tensor(a)), "cpu")
        if torch.is_autocast_enabled(device):
            with torch.autocast(device_type=device, enabled=False):
                return function(*args, **kwargs)
        return function(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
