"""Networks: registered depth and pose networks (see ``build.py`` for the contracts)."""

from plgin_train.networks.build import NETWORKS, DepthNet, PoseNet, build_network

__all__ = ["NETWORKS", "DepthNet", "PoseNet", "build_network"]
