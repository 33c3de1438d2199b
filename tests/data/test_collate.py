"""collate_batch: per-image ground truth of mixed sizes stays a list; everything else is stacked."""

from __future__ import annotations

import torch

from plgin_train.data.build import collate_batch
from plgin_train.trainer import to_device


def test_mixed_gt_sizes_collate_to_a_list_and_the_rest_stacks() -> None:
    items = [
        {("color", 0, 0): torch.full((3, 4, 8), float(i)), "index": torch.tensor(i), "depth_gt": torch.ones(1, h, w)}
        for i, (h, w) in enumerate([(6, 10), (5, 9), (6, 10)])
    ]
    batch = collate_batch(items)
    assert batch[("color", 0, 0)].shape == (3, 3, 4, 8)
    assert batch[("color", 0, 0)][:, 0, 0, 0].tolist() == [0.0, 1.0, 2.0]
    assert batch["index"].tolist() == [0, 1, 2]
    assert [tuple(g.shape) for g in batch["depth_gt"]] == [(1, 6, 10), (1, 5, 9), (1, 6, 10)]
    moved = to_device(batch, torch.device("cpu"))
    assert isinstance(moved["depth_gt"], list) and moved["depth_gt"][1].shape == (1, 5, 9)


def test_items_without_gt_collate_as_before() -> None:
    items = [{("K", 0): torch.eye(4) * (i + 1)} for i in range(2)]
    batch = collate_batch(items)
    assert batch[("K", 0)].shape == (2, 4, 4) and batch[("K", 0)][1, 0, 0] == 2.0
    assert collate_batch([]) == {}
