"""The registry: registration, duplicates, unknown names, parameter validation and injection."""

from __future__ import annotations

import pytest

from plgin_train.registry import ConfigError, Registry


def make_registry() -> Registry:
    registry = Registry("widget")

    @registry.register("gear")
    class Gear:
        def __init__(self, *, teeth: int = 12, frame_ids: tuple = (0,)):
            self.teeth, self.frame_ids = teeth, frame_ids

    @registry.register("spring")
    class Spring:
        def __init__(self, *, stiffness: float = 1.0):
            self.stiffness = stiffness

    return registry


def test_build_passes_params_and_only_accepted_injections():
    registry = make_registry()
    gear = registry.build("gear", {"teeth": 30}, frame_ids=(0, -1, 1))
    assert gear.teeth == 30 and gear.frame_ids == (0, -1, 1)
    spring = registry.build("spring", {}, frame_ids=(0, -1, 1))  # Spring does not declare frame_ids
    assert spring.stiffness == 1.0
    assert registry.names() == ["gear", "spring"] and "gear" in registry


def test_duplicate_registration_fails():
    registry = make_registry()
    with pytest.raises(KeyError, match="widget 'gear' is already registered"):
        registry.register("gear")(object)


def test_unknown_name_lists_registered():
    with pytest.raises(
        ConfigError, match=r"parts.0: unknown widget 'gaer'; did you mean 'gear'\? Registered widgets: gear, spring"
    ):
        make_registry().build("gaer", {}, where="parts.0")


def test_unknown_parameter_names_dotted_path():
    with pytest.raises(
        ConfigError, match=r"unknown key 'parts.0.teth'; did you mean 'parts.0.teeth'\? \(widget 'gear'\)"
    ):
        make_registry().build("gear", {"teth": 3}, where="parts.0")


def test_injected_parameters_are_not_user_settable():
    with pytest.raises(ConfigError, match="unknown key 'parts.0.frame_ids'"):
        make_registry().build("gear", {"frame_ids": [0]}, where="parts.0", frame_ids=(0,))
