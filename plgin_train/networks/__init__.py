"""Networks: registered depth and pose networks (see ``build.py`` for the contracts).

Importing this package registers every network: ``resnet_depth``, ``resnet_pose``, ``posecnn``
(monodepth2.py), ``dispnet`` (dispnet.py) and ``posexpnet`` (posexpnet.py).
"""

from plgin_train.networks import dispnet, monodepth2, posexpnet  # noqa: F401  (registration)
from plgin_train.networks.build import NETWORKS, DepthNet, PoseNet, build_network

__all__ = ["NETWORKS", "DepthNet", "PoseNet", "build_network"]
