"""Experiments built on the trainer and the evaluators: reproducing the paper's rows (:mod:`.reproduce`) and
comparing configs over seeds (:mod:`.compare`). Nothing below this package imports it."""
