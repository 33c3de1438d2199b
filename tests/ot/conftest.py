"""The ``one_thread`` fixture of the Sinkhorn tests (defined with the geometric loss tests' inputs)."""

from tests.losses.conftest import one_thread  # noqa: F401  (a fixture, found by name)
