"""``python -m plgin_train.data.synthetic``: see ``plgin_train.data.synthetic.cli``."""

from plgin_train.data.synthetic.cli import main

raise SystemExit(main())
