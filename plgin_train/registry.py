"""A small explicit registry: a dict of names to classes, a ``register`` decorator and a checked ``build``.

The three families live here, below everything that uses them: ``NETWORKS``, ``LOSSES`` and ``DATASETS`` (also
importable from their packages' ``build`` modules). Each is filled by the ``register`` decorators of its package
(``plgin_train.networks``, ``plgin_train.losses``, ``plgin_train.data``), and a lookup imports that package
first: so the config checks names against them while importing nothing but this module, and the imports of the
project run one way (the package imports the registry, never the reverse, except for this lookup by name, which
runs when a name is looked up and never while a module is being imported).
Parameters of a registered class are its ``__init__`` keyword arguments: their defaults and type
annotations are the documentation and the validation schema of the corresponding YAML entry.
Entries defined outside the project register when their module is imported: ``import_modules`` imports the
modules that the config's ``imports`` list names (docs/extending.md).
"""

from __future__ import annotations

import difflib
import importlib
import inspect
import os
import sys
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration problem, reported with the dotted path of the offending key."""


def closest(name: str, candidates: Iterable[str]) -> str | None:
    """Return the candidate most similar to ``name`` or None when nothing is close."""
    candidates = list(candidates)
    matches = difflib.get_close_matches(name, candidates, n=1, cutoff=0.6)
    if matches:
        return matches[0]
    # "lr_rate" -> "lr": a shared prefix is a strong hint even when the edit ratio is low
    prefixed = [c for c in candidates if name.startswith(c) or c.startswith(name)]
    if prefixed:
        return max(prefixed, key=len)
    matches = difflib.get_close_matches(name, candidates, n=1, cutoff=0.4)
    return matches[0] if matches else None


def unknown_message(kind: str, name: str, candidates: Iterable[str]) -> str:
    """Build "unknown key 'x'; did you mean 'y'?" style messages."""
    candidates = sorted(candidates)
    guess = closest(name.rsplit(".", 1)[-1], candidates)
    message = f"unknown {kind} '{name}'"
    if guess is not None:
        prefix = name.rsplit(".", 1)[0] + "." if "." in name else ""
        message += f"; did you mean '{prefix}{guess}'?"
    return message


class Registry:
    """Maps names to classes (or factories) of one family.

    Example::

        LOSSES = Registry("loss")

        @LOSSES.register("photometric")
        class PhotometricLoss(nn.Module): ...

        loss = LOSSES.build("photometric", {"weight": 1.0}, where="losses.0")


    Args:
        family: what an entry is ("loss"), for messages.
        provider: the package whose import registers the entries, imported on the first lookup (None: the
            entries are registered by whoever made the registry).
    """

    def __init__(self, family: str, provider: str | None = None) -> None:
        self.family = family
        self.plural = family + ("es" if family.endswith("s") else "s")
        self.provider = provider
        self._provided = provider is None
        self._entries: dict[str, Callable[..., Any]] = {}

    def _provide(self) -> None:
        """Import the provider package once, so that its entries are registered before a lookup."""
        if self._provided:
            return
        # Marked first: the package's own lookups while it is being imported must not import it again.
        self._provided = True
        try:
            importlib.import_module(self.provider)
        except BaseException:
            self._provided = False
            raise

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator registering ``obj`` under ``name``; a duplicate name is an error."""

        def decorator(obj: T) -> T:
            if name in self._entries:
                raise KeyError(f"{self.family} '{name}' is already registered by {self._entries[name]!r}")
            self._entries[name] = obj  # type: ignore[assignment]
            return obj

        return decorator

    def unregister(self, name: str) -> None:
        """Remove entry ``name`` (a test that registers a temporary entry restores the registry with it).

        Raises:
            KeyError: nothing is registered under ``name``.
        """
        del self._entries[name]

    def names(self) -> list[str]:
        self._provide()
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        self._provide()
        return name in self._entries

    def get(self, name: str, where: str = "name") -> Callable[..., Any]:
        """Return the entry, or raise ConfigError listing what is registered."""
        self._provide()
        if name not in self._entries:
            guess = closest(str(name), self._entries)
            hint = f"; did you mean '{guess}'?" if guess else "."
            raise ConfigError(
                f"{where}: unknown {self.family} '{name}'{hint} Registered {self.plural}: {', '.join(self.names())}"
            )
        return self._entries[name]

    def parameters(self, name: str) -> dict[str, inspect.Parameter]:
        """User-settable keyword parameters of an entry (excluding injected ones, see ``build``)."""
        signature = inspect.signature(self.get(name))
        return {
            key: p
            for key, p in signature.parameters.items()
            if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD) and key != "self"
        }

    def validate(self, name: str, params: dict[str, Any], where: str, injected: Iterable[str] = ()) -> None:
        """Check that every key of ``params`` is an accepted parameter of entry ``name``."""
        accepted = {k for k in self.parameters(name) if k not in set(injected)}
        for key in params:
            if key not in accepted:
                raise ConfigError(unknown_message("key", f"{where}.{key}", accepted) + f" ({self.family} '{name}')")

    def build(self, name: str, params: dict[str, Any] | None = None, where: str = "name", **injected: Any) -> Any:
        """Instantiate entry ``name`` with user ``params`` (validated) plus framework-injected keywords.

        Args:
            name: registered name.
            params: keyword arguments from the config; unknown keys raise ConfigError naming ``where.key``.
            where: dotted config path used in error messages (e.g. ``losses.1``).
            injected: keywords the framework supplies (frame ids, scales...), passed only if accepted.
        """
        params = dict(params or {})
        entry = self.get(name, where)
        self.validate(name, params, where, injected=injected)
        accepted = self.parameters(name)
        extra = {k: v for k, v in injected.items() if k in accepted}
        return entry(**params, **extra)


def import_modules(modules: Iterable[str], where: str = "imports") -> None:
    """Import each dotted module name (``my_package.my_loss``), so that its ``register`` decorators run.

    A name is looked up on ``sys.path`` and then in the working directory, which ``python -m`` puts on the path
    and the ``plgin-train`` script does not (the directory is then appended to ``sys.path``, so that worker
    processes find the module too): ``imports=[examples.losses.depth_prior]`` works from the repository root
    either way. Importing a module a second time does nothing (Python keeps it in ``sys.modules``).

    Raises:
        ConfigError: a module cannot be imported, naming ``where.<index>`` and the import error.
    """
    for index, module in enumerate(modules):
        try:
            try:
                importlib.import_module(module)
            except ModuleNotFoundError as error:
                top = module.split(".", 1)[0]
                if error.name != top or os.getcwd() in sys.path:
                    raise
                sys.path.append(os.getcwd())
                importlib.import_module(module)
        except ImportError as error:
            raise ConfigError(f"'{where}.{index}': cannot import module '{module}' ({error})") from None


#: Networks (``plgin_train.networks``), losses (``plgin_train.losses``) and datasets (``plgin_train.data``).
NETWORKS = Registry("network", provider="plgin_train.networks")
LOSSES = Registry("loss", provider="plgin_train.losses")
DATASETS = Registry("dataset", provider="plgin_train.data")
