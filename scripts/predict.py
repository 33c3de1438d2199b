"""Predict depth for images of any size with a trained checkpoint.

``python scripts/predict.py --checkpoint RUN_OR_FILE --input IMG_OR_FOLDER --out DIR [--device auto]
[--batch_size 8]`` writes ``<name>_depth.npy`` (float32 at the image's size, relative scale),
``<name>_disp.png`` (colour map) and ``<name>_pair.png`` (image | colour map) per image.

The logic lives in :func:`plgin_train.eval.predict.main`.
"""

import sys

from plgin_train.eval.predict import main

if __name__ == "__main__":
    sys.exit(main())
