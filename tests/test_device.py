"""plgin_train.device.resolve_device: one rule for train.device and every tool's --device."""

from __future__ import annotations

import pytest
import torch

from plgin_train.device import resolve_device
from plgin_train.registry import ConfigError


def test_auto_is_the_cpu_without_cuda_and_names_are_validated(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    assert resolve_device("cpu") == resolve_device(torch.device("cpu")) == torch.device("cpu")
    with pytest.raises(ConfigError, match=r"'--device': 'gpu' is not a device \(auto \| cpu \| cuda \| cuda:N\)"):
        resolve_device("gpu", option="--device")
    with pytest.raises(ConfigError, match=r"no CUDA device is available \(use --device cpu\)"):
        resolve_device("cuda:0", option="--device")
    with pytest.raises(ConfigError, match=r"'train.device': 'cuda'.*\(use train.device=cpu\)"):
        resolve_device("cuda", option="train.device")


def test_cuda_is_the_local_gpu_and_an_index_must_exist(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto") == torch.device("cuda:0")
    assert resolve_device("cuda", local_rank=1) == torch.device("cuda:1")
    assert resolve_device("cuda:1") == torch.device("cuda:1")
    with pytest.raises(ConfigError, match=r"'cuda:2' but only 2 CUDA device\(s\) exist"):
        resolve_device("cuda:2")
