"""A small explicit registry: a dict of names to classes, a ``register`` decorator and a checked ``build``.

Each family (networks, losses, datasets) declares one ``Registry`` next to its ``build_*`` function.
Parameters of a registered class are its ``__init__`` keyword arguments: their defaults and type
annotations are the documentation and the validation schema of the corresponding YAML entry.
"""

from __future__ import annotations

import difflib
import inspect
from typing import Any, Callable, Iterable, TypeVar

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
    """

    def __init__(self, family: str) -> None:
        self.family = family
        self.plural = family + ("es" if family.endswith("s") else "s")
        self._entries: dict[str, Callable[..., Any]] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator registering ``obj`` under ``name``; a duplicate name is an error."""

        def decorator(obj: T) -> T:
            if name in self._entries:
                raise KeyError(f"{self.family} '{name}' is already registered by {self._entries[name]!r}")
            self._entries[name] = obj  # type: ignore[assignment]
            return obj

        return decorator

    def names(self) -> list[str]:
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        return name in self._entries

    def get(self, name: str, where: str = "name") -> Callable[..., Any]:
        """Return the entry, or raise ConfigError listing what is registered."""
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
