"""Dataset registry.

A registered dataset is a ``torch.utils.data.Dataset`` whose items follow ``plgin_train.schema``.
Its constructor takes ``root``, ``filenames`` (split lines), ``is_train`` and the ``data.*`` settings
as keyword arguments (see ``KittiRawDataset``).
"""

from __future__ import annotations

from plgin_train.registry import Registry

DATASETS = Registry("dataset")
