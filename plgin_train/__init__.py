"""plgin-train: self-supervised monocular depth and ego-motion with pluggable geometric consistency losses."""

__version__ = "0.1.0"
