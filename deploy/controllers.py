"""Controllers by name, for every command that builds a loop from a config
(demo, replay, ``kbarena run``, the controller node). A controller is anything
with ``decide(state: ArenaState) -> LightCommand``; a new kind registers a
factory ``factory(cfg) -> controller`` here with :func:`register_controller`."""
from __future__ import annotations

from typing import Callable

from arena.errors import ConfigError

_FACTORIES: dict[str, Callable] = {}


def register_controller(name: str, factory: Callable) -> None:
    _FACTORIES[name] = factory


def controller_names() -> tuple[str, ...]:
    return tuple(_FACTORIES)


def make_controller(name: str, cfg):
    """The controller ``name`` for arena config ``cfg``.

    Parameters
    ----------
    name : str
        ``baseline`` (gather and push), ``policy`` (the shipped AC-REPS
        movement policies, routed by the baseline), or a registered name.
    cfg : ArenaConfig
    """
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ConfigError(cfg.file, "controller", f"must be one of {', '.join(_FACTORIES)}; got {name!r}") from None
    return factory(cfg)


def _baseline(cfg):
    from .demo import baseline_for

    return baseline_for(cfg)


def _policy(cfg):
    from .demo import policy_controller_for

    return policy_controller_for(cfg)


register_controller("baseline", _baseline)
register_controller("policy", _policy)
