"""``python -m plgin_train --config FILE.yaml [key=value ...]``."""

from plgin_train.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
