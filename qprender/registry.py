"""Components by name: one registry shape for every kind of component.

A `Registry` maps the name a component already has (``force_space``,
``virtual_grasp``, ``sim``) to where it lives, as a ``"package.module:attribute"``
string that is imported only when the name is used, so listing names imports nothing.
Besides the built-ins, each registry reads a Python entry-point group: an installed
package adds a component by declaring, in its own ``pyproject.toml``::

    [project.entry-points."qprender.strategies"]
    weighted_force_space = "my_package.module:WeightedForceSpaceConfig"

This module is the mechanism only; the registries themselves, and the schemas they name,
live with the application's schemas ([`qprender.app.schemas`][qprender.app.schemas], one module per
family):

============================  =========================  =====================================
registry                      entry-point group          an entry is
============================  =========================  =====================================
``STRATEGIES``                ``qprender.strategies``    the strategy's configuration schema
``CONSTRAINTS``               ``qprender.constraints``   the constraint's configuration schema
``SCENARIOS``                 ``qprender.scenarios``     the scenario's configuration schema
``ESTIMATORS``                ``qprender.estimators``    a K_st estimator's schema
``DEVICES``                   ``qprender.devices``       a device kind's schema
============================  =========================  =====================================

A schema is a pydantic model with a ``name`` (or, for estimators and devices, ``kind``)
literal equal to its registry name and a ``build(context)`` method returning the runtime
object (a device's schema has ``open`` instead); see [`qprender.app.schemas`][qprender.app.schemas]
and
``docs/plugins.md``. Nothing here names the application: the core lists no component.
The native solver backends are a registry of the same shape,
``qprender.solvers.registry.NATIVE`` (group ``qprender.solvers``, an entry is a backend
class), whose names are listed by [`qprender.available_solvers()`][qprender.available_solvers] only
where their
module imports.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from importlib import metadata
from typing import Any

from .errors import ConfigurationError
from .errors import PluginError as PluginError  # defined in the one hierarchy, used here

#: Where a component comes from when it is not a plugin.
BUILT_IN = "qprender"


@dataclass(frozen=True)
class Entry:
    """One registered component: its name, ``"module:attribute"`` target and origin (the
    distribution that declared it, or `BUILT_IN`)."""

    name: str
    target: str
    origin: str = BUILT_IN




class Registry:
    """Components of one kind by name (see the module docstring).

    Args:
        kind: what the components are, for messages ("strategy").
        group: the entry-point group read for plugins ("qprender.strategies").
        builtins: name → ``"module:attribute"`` of the components qprender ships.
        field: the configuration field that names a component, for error messages.
    """

    def __init__(self, kind: str, group: str, builtins: Mapping[str, str],
                 field: str = "name") -> None:
        self.kind, self.group, self.field = kind, group, field
        self._builtins = {name: Entry(name, target) for name, target in builtins.items()}
        self._added: dict[str, Entry] = {}
        self._plugins: dict[str, Entry] | None = None  # read on first use

    def _plugin_entries(self) -> dict[str, Entry]:
        if self._plugins is None:
            found: dict[str, Entry] = {}
            for ep in metadata.entry_points(group=self.group):
                dist = ep.dist.name if ep.dist is not None else "an installed package"
                found.setdefault(ep.name, Entry(ep.name, ep.value, dist))
            self._plugins = found
        return self._plugins

    def entries(self) -> list[Entry]:
        """Every component, built-ins first (in the order qprender lists them), then
        plugins and registrations by name. A plugin never replaces a built-in."""
        merged = dict(self._builtins)
        for entry in sorted(self._plugin_entries().values(), key=lambda e: e.name):
            merged.setdefault(entry.name, entry)
        merged.update({n: e for n, e in self._added.items() if n not in self._builtins})
        return list(merged.values())

    def names(self) -> list[str]:
        """The registered names (nothing is imported)."""
        return [e.name for e in self.entries()]

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self.names()

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def entry(self, name: str) -> Entry:
        """The entry of ``name``.

        Raises:
            ConfigurationError: unknown name; the message lists the known ones.
        """
        for entry in self.entries():
            if entry.name == name:
                return entry
        raise ConfigurationError(self.field, f"unknown {self.kind} {name!r}; known: "
                                 f"{', '.join(self.names())}", name)

    def load(self, name: str) -> Any:
        """The component registered as ``name``, imported now.

        Raises:
            ConfigurationError: unknown name.
            PluginError: the target cannot be imported or has no such attribute.
        """
        entry = self.entry(name)
        return load_target(entry.target, f"{self.kind} {name!r} from {entry.origin}",
                           self.field)

    def load_all(self) -> dict[str, Any]:
        """Every component by name, imported now."""
        return {name: self.load(name) for name in self.names()}

    def register(self, name: str, target: str) -> None:
        """Add ``name`` → ``"module:attribute"`` in this process (a plugin without
        packaging: tests, notebooks). A built-in name cannot be replaced.

        Raises:
            ConfigurationError: the target is not ``"module:attribute"``, or the name is a
                built-in.
        """
        if not isinstance(target, str) or ":" not in target:
            raise ConfigurationError(self.field, f"a {self.kind} target must be "
                                     f"'package.module:Attribute', got {target!r}", target)
        if name in self._builtins:
            raise ConfigurationError(self.field, f"{name!r} is a built-in {self.kind}; "
                                     "choose another name", name)
        self._added[name] = Entry(name, target, "register()")

    def unregister(self, name: str) -> None:
        """Remove a name added with `register()` (no-op otherwise)."""
        self._added.pop(name, None)

    def refresh(self) -> None:
        """Read the entry points again (after installing a plugin in this process)."""
        importlib.invalidate_caches()  # the path finders cache directory listings
        self._plugins = None


def load_target(target: str, what: str, field: str = "name") -> Any:
    """Import ``"package.module:attribute"``.

    Raises:
        PluginError: naming ``what`` and the import error.
    """
    module, _, attribute = target.partition(":")
    try:
        obj = importlib.import_module(module)
    except ImportError as exc:
        raise PluginError(field, f"{what} cannot be imported ({target}): {exc}",
                          target) from exc
    for part in attribute.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PluginError(field, f"{what}: {module} has no {attribute!r} ({target})",
                              target) from None
    return obj
