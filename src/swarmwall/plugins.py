"""What the three plug-in registries share (controllers, ``swarmwall.controllers``; metrics,
``swarmwall.metrics``; layouts, ``swarmwall.world.layouts``): adding a spec to a registry, and
loading the specs of an entry-point group, each broken or foreign entry point reported in one line
that names its distribution (docs/plugins.md)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from importlib import metadata
from types import ModuleType
from typing import Any

from swarmwall.config import Config, register_section


def add(table: dict[str, Any], spec: Any, source: str | None, kind: str, error: type[Exception]) -> Any:
    """``spec`` (with ``source`` set, if given) into ``table`` under its name; a name already taken
    by another spec is ``error``; a spec's config ``section``, if any, becomes a top-level one."""
    if source is not None:
        spec = replace(spec, source=source)
    known = table.get(spec.name)
    if known is not None and known != spec:
        raise error(f"{kind} {spec.name!r} from {spec.source} clashes with the one from {known.source}")
    section = getattr(spec, "section", None)
    if section is not None and section not in Config.model_fields:
        register_section(section, spec.config)
    table[spec.name] = spec
    return spec


def load_group(group: str, cls: type, kind: str, register: Callable[[Any, str], Any],
               error: type[Exception]) -> None:
    """``register(spec, source)`` for every entry point of ``group``: one names a module with a
    ``SPEC`` of type ``cls``, or such a spec; anything else, or a failing import, is ``error``."""
    for ep in metadata.entry_points(group=group):
        dist = f"{ep.dist.name} {ep.dist.version}" if ep.dist is not None else "?"
        where = f"{dist} (entry point {ep.name} = {ep.value})"
        try:
            obj = ep.load()
        except Exception as err:  # a broken plug-in is reported as one line, naming it
            raise error(f"cannot load {kind} plug-in {where}: {type(err).__name__}: {err}") from None
        spec = getattr(obj, "SPEC", None) if isinstance(obj, ModuleType) else obj
        if not isinstance(spec, cls):
            raise error(f"{where} is not a {kind} (a module with a SPEC, or a {cls.__name__})")
        register(spec, where)


def load_once(scope: dict[str, Any], group: str, cls: type, kind: str, register: Callable[[Any, str], Any],
              error: type[Exception]) -> None:
    """:func:`load_group` the first time a registry asks (its module's ``_loaded_plugins``, in
    ``scope``, is then True; a test sets it back to False to load again)."""
    if not scope["_loaded_plugins"]:
        scope["_loaded_plugins"] = True
        load_group(group, cls, kind, register, error)


def section_keys(section: str | None, config: type | None) -> list[str]:
    """``section.key`` of each value of a plug-in's own config section (none without one)."""
    return [] if config is None else [f"{section}.{k}" for k in config.model_fields]
