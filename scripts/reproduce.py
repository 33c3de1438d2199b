"""Train and evaluate rows of the PLG-IN tables and compare them with the paper.

``python scripts/reproduce.py --rows monodepth2_416x128,monodepth2_416x128_wcl --kitti_raw DIR --kitti_odom DIR
[--steps N] [--out reproduction] [--synthetic] [--device auto] [key=value ...]`` writes
``<out>/results.md``, ``<out>/results.json`` and ``<out>/figure1.png``; ``--list`` shows the rows.

The same as ``plgin-train reproduce ...``; the logic lives in :func:`plgin_train.experiments.reproduce.main`.
"""

import sys

from plgin_train.experiments.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
