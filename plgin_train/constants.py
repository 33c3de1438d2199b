"""Constants shared by several modules (each module keeps its own private ones)."""

from __future__ import annotations

#: Frames per ATE snippet (Zhou et al.'s pose protocol): the evaluator's snippets and the predictor's windows.
SNIPPET_LENGTH = 5
#: Table column headers of the depth metrics (``plgin_train.eval.depth.METRIC_NAMES``) in the reports.
METRIC_HEADERS = {
    "abs_rel": "Abs Rel",
    "sq_rel": "Sq Rel",
    "rmse": "RMSE",
    "rmse_log": "RMSE log",
    "a1": "δ<1.25",
    "a2": "δ<1.25²",
    "a3": "δ<1.25³",
}
