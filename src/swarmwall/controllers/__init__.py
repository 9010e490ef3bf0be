"""Controller registry: name -> :class:`~swarmwall.controllers.spec.ControllerSpec`.

A controller is one module: its state (or mode) codes, a numba ``decide`` function
(``controllers.api``), an optional parameter record and config section, and its ``SPEC``. The
package's own controllers are listed in ``_BUILT_IN``; controllers of other packages are found
through the entry-point group ``swarmwall.controllers`` (an entry point names a module with a
``SPEC``, or a ``ControllerSpec``; docs/plugins.md). Both kinds run through the same kernels: the
step receives the controller's ``decide`` and its parameter record, nothing is dispatched on a
controller id. State codes index the per-state robot counts stored with the metrics, ``n_<state>``.
"""

from __future__ import annotations

from dataclasses import replace
from importlib import metadata
from types import ModuleType
from typing import Any

from swarmwall.config import PLUGIN_GROUP, Config, register_section, validate_section
from swarmwall.controllers import crw, minimal, potential, rl, rl_seek, sm
from swarmwall.controllers.spec import MAX_STATES, ControllerSpec
from swarmwall.errors import ControllerError, UnknownControllerError

_BUILT_IN = (sm, rl, crw, potential, minimal, rl_seek)

CONTROLLERS: dict[str, ControllerSpec] = {m.SPEC.name: m.SPEC for m in _BUILT_IN}
_loaded_plugins = False


def _spec_of(obj: Any, where: str) -> ControllerSpec:
    spec = getattr(obj, "SPEC", None) if isinstance(obj, ModuleType) else obj
    if not isinstance(spec, ControllerSpec):
        raise ControllerError(f"{where} is not a controller (a module with a SPEC, or a ControllerSpec)")
    return spec


def register(spec: ControllerSpec, source: str | None = None) -> ControllerSpec:
    """Add a controller (``source``: where it comes from, for ``swarmwall controllers``); its config
    section, if any, becomes a top-level config section. A name already taken is refused."""
    if source is not None:
        spec = replace(spec, source=source)
    known = CONTROLLERS.get(spec.name)
    if known is not None and known != spec:
        raise ControllerError(f"controller {spec.name!r} from {spec.source} clashes with the one from {known.source}")
    if spec.section is not None and spec.section not in Config.model_fields:
        register_section(spec.section, spec.config)
    CONTROLLERS[spec.name] = spec
    return spec


def load_plugins() -> None:
    """Register the controllers of the entry-point group ``swarmwall.controllers`` (once)."""
    global _loaded_plugins
    if _loaded_plugins:
        return
    _loaded_plugins = True
    for ep in metadata.entry_points(group=PLUGIN_GROUP):
        dist = f"{ep.dist.name} {ep.dist.version}" if ep.dist is not None else "?"
        where = f"{dist} (entry point {ep.name} = {ep.value})"
        try:
            obj = ep.load()
        except Exception as err:  # a broken plug-in is reported as one line, naming it
            raise ControllerError(f"cannot load controller plug-in {where}: {type(err).__name__}: {err}") from None
        register(_spec_of(obj, where), source=where)


def all_controllers() -> dict[str, ControllerSpec]:
    """Every controller: the built-in ones, then the installed plug-ins."""
    load_plugins()
    return CONTROLLERS


def get_controller(name: str) -> ControllerSpec:
    try:
        return CONTROLLERS[name]
    except KeyError:
        pass
    load_plugins()
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise UnknownControllerError(
            f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})") from None


def section_of(spec: ControllerSpec, cfg: Config) -> Any:
    """The controller's validated config section (its defaults where the config has none), or None."""
    if spec.config is None:
        return None
    value = cfg.section(spec.section)
    return value if isinstance(value, spec.config) else validate_section(spec.config, spec.section, value)


def full_dump(cfg: Config) -> dict[str, Any]:
    """``cfg.to_dict()`` with the section of every controller loaded, at its defaults where ``cfg``
    has none (what a value of a plug-in's section is, before it is set)."""
    data = cfg.to_dict()
    for spec in all_controllers().values():
        if spec.config is not None and spec.section not in data:
            data[spec.section] = section_of(spec, cfg).model_dump(mode="json")
    return data


def controller_params(spec: ControllerSpec, cfg: Config) -> tuple:
    """The controller's own parameter record for the kernels (``ControllerSpec.params``)."""
    return spec.params(cfg, section_of(spec, cfg))


__all__ = ["CONTROLLERS", "ControllerSpec", "UnknownControllerError", "get_controller", "MAX_STATES", "register",
           "load_plugins", "all_controllers", "section_of", "controller_params", "full_dump"]
