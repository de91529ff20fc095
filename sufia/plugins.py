"""One registry shape for every plugin kind: tasks, perception modules, LLM providers.

A plugin is a Python entry point in the kind's group (``sufia.tasks``, ``sufia.perception``,
``sufia.providers``), declared in a distribution's metadata, sufia's own in pyproject.toml::

    [project.entry-points."sufia.tasks"]
    needle_lift = "sufia.tasks.needle_lift:NeedleLift"

so a third-party package adds a task or a perception module by installing itself; nothing in
sufia names it. Discovery reads only the metadata: a plugin's module is imported when the plugin
is chosen (:meth:`PluginRegistry.load`), never when the kinds are listed. :meth:`register` is the
same mechanism called directly (tests, notebooks): a ``module:attribute`` target, loaded lazily.

A name declared twice, by two distributions or by a distribution and a ``register`` call, is an
error naming both declarations, the same for every kind.

The metadata scan (about 20 ms over 150 installed distributions) is kept while ``sys.path`` stays
the same (its distinct entries, in order); a package installed into a directory already on the path is seen by the next process.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from sufia.errors import UnknownName, UsageError

T = TypeVar("T")


class DuplicatePlugin(UsageError):
    """Two declarations of one plugin name in one kind."""


class PluginUnavailable(UsageError):
    """A declared plugin that cannot be imported or is not the kind it claims to be."""


@dataclass(frozen=True)
class PluginEntry:
    """One declared plugin: its name, ``module:attribute`` target and who declared it."""

    name: str
    target: str
    origin: str  # "distribution sufia 0.1.0", or "register() call"
    extras: tuple[str, ...] = ()  # the distribution extras the plugin needs (install hint)
    distribution: str | None = None

    def describe(self) -> str:
        return f"{self.target} (from {self.origin})"

    def install_hint(self) -> str | None:
        if not self.extras or not self.distribution:
            return None
        return f"pip install '{self.distribution}[{','.join(self.extras)}]'"


class PluginRegistry(Generic[T]):
    """The plugins of one kind, keyed by name. ``check`` validates what a target loads to."""

    def __init__(self, kind: str, group: str, check: Callable[[str, Any], T] | None = None):
        self.kind, self.group = kind, group
        self._check = check
        self._registered: dict[str, PluginEntry] = {}
        self._loaded: dict[str, T] = {}
        self._scanned: tuple[tuple[str, ...], list[PluginEntry]] | None = None

    # --- discovery (metadata only) ------------------------------------------------------------
    def entries(self) -> dict[str, PluginEntry]:
        """Every declared plugin of this kind; raises DuplicatePlugin on a name declared twice."""
        found: dict[str, PluginEntry] = {}
        for entry in self._entry_points():
            self._add(found, entry)
        for entry in self._registered.values():
            self._add(found, entry)
        return found

    def _entry_points(self) -> list[PluginEntry]:
        # A directory on the path twice finds nothing new the second time (a script that inserts its
        # directory at import does it again in each spawned or forked worker that re-runs it).
        path = tuple(dict.fromkeys(sys.path))
        if self._scanned is None or self._scanned[0] != path:
            entries = []
            for point in importlib.metadata.entry_points(group=self.group):
                dist = point.dist
                origin = f"distribution {dist.name} {dist.version}" if dist is not None else "an unnamed distribution"
                target = f"{point.module}:{point.attr}" if point.attr else point.module
                entries.append(PluginEntry(point.name, target, origin, tuple(point.extras),
                                           dist.name if dist is not None else None))
            self._scanned = (path, entries)
        return self._scanned[1]

    def names(self) -> list[str]:
        return sorted(self.entries())

    def _add(self, found: dict[str, PluginEntry], entry: PluginEntry) -> None:
        previous = found.get(entry.name)
        if previous is not None:
            raise DuplicatePlugin(
                f"{self.kind} {entry.name!r} is declared twice: {previous.describe()} and {entry.describe()}"
            )
        found[entry.name] = entry

    # --- registration -------------------------------------------------------------------------
    def register(self, name: str, target: str) -> None:
        """Declare plugin ``name`` as ``module:attribute`` (imported when chosen), as an entry point would."""
        if ":" not in target:
            raise UsageError(f"{self.kind} {name!r}: target {target!r} must be 'module:attribute'")
        entry = PluginEntry(name, target, "register() call")
        self._add(self.entries(), entry)
        self._registered[name] = entry

    def unregister(self, name: str) -> None:
        """Forget a plugin declared by :meth:`register` (entry points stay)."""
        entry = self._registered.pop(name, None)
        if entry is not None:
            self._loaded.pop(f"{name}={entry.target}", None)

    # --- loading (imports the one plugin chosen) ----------------------------------------------
    def load(self, name: str) -> T:
        entries = self.entries()
        if name not in entries:
            raise UnknownName(self.kind, name, sorted(entries) or ("(none installed)",))
        entry = entries[name]
        key = f"{name}={entry.target}"
        if key not in self._loaded:
            self._loaded[key] = self._import(entry)
        return self._loaded[key]

    def _import(self, entry: PluginEntry) -> T:
        module_name, _, attribute = entry.target.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as error:
            hint = entry.install_hint()
            raise PluginUnavailable(
                f"{self.kind} {entry.name!r} is not available: {error}" + (f"; {hint}" if hint else "")
            ) from None
        value: Any = module
        for part in attribute.split(".") if attribute else ():
            try:
                value = getattr(value, part)
            except AttributeError:
                raise PluginUnavailable(f"{self.kind} {entry.name!r}: {module_name} has no {attribute}") from None
        return self._check(entry.name, value) if self._check is not None else value


def subclass_check(kind: str, base: type, name_attribute: str = "name") -> Callable[[str, Any], Any]:
    """A ``check`` for plugins that are classes: a subclass of ``base`` whose ``name`` is the entry's name."""

    def check(name: str, value: Any) -> Any:
        if not (isinstance(value, type) and issubclass(value, base)):
            raise PluginUnavailable(f"{kind} {name!r} loads {value!r}, which is not a {base.__name__} subclass")
        declared = getattr(value, name_attribute, None)
        if declared != name:
            raise PluginUnavailable(
                f"{kind} {name!r} loads {value.__module__}.{value.__qualname__}, whose {name_attribute} is {declared!r}"
            )
        return value

    return check
