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

from typing import Any

from swarmwall.config import PLUGIN_GROUP, Config, validate_section
from swarmwall.controllers import continuous, crw, minimal, potential, rl, rl_seek, sm
from swarmwall.controllers.spec import MAX_STATES, ControllerSpec
from swarmwall.errors import ControllerError, UnknownControllerError
from swarmwall.plugins import add, load_once

_BUILT_IN = (sm, rl, crw, potential, minimal, continuous, rl_seek)

CONTROLLERS: dict[str, ControllerSpec] = {m.SPEC.name: m.SPEC for m in _BUILT_IN}
_loaded_plugins = False


def register(spec: ControllerSpec, source: str | None = None) -> ControllerSpec:
    """Add a controller (``source``: where it comes from, for ``swarmwall controllers``); its config
    section, if any, becomes a top-level config section. A name already taken is refused."""
    return add(CONTROLLERS, spec, source, "controller", ControllerError)


def load_plugins() -> None:
    """Register the controllers of the entry-point group ``swarmwall.controllers`` (once)."""
    load_once(globals(), PLUGIN_GROUP, ControllerSpec, "controller", register, ControllerError)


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
