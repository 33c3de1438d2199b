"""Compare configs over seeds with error bars.

``python scripts/compare.py --configs A B [C ...] --seeds 0,1,2 [--steps N] [--out DIR] [key=value ...]``
trains every config x seed (reusing finished runs, resuming interrupted ones), evaluates each on the test split
and writes ``<out>/results.md``, ``<out>/results.json`` and ``<out>/seeds.png``.

The same as ``plgin-train compare ...``; the logic lives in :func:`plgin_train.experiments.compare.main`.
"""

import sys

from plgin_train.experiments.compare import main

if __name__ == "__main__":
    sys.exit(main())
