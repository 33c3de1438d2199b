"""Constants shared by several modules (each module keeps its own private ones)."""

from __future__ import annotations

#: Frames per ATE snippet (Zhou et al.'s pose protocol): the evaluator's snippets and the predictor's windows.
SNIPPET_LENGTH = 5
