"""Planner specs: from the name in a scenario to a constructed planner.

A planner is named in one of three ways, wherever a name is accepted
(``planner.name`` in a scenario file, ``--planner`` of ``jet-mj run``,
``montecarlo`` and ``calibrate``):

- a bundled name, one of :data:`jet_mj.scenario.PLANNERS` (``jet``,
  ``greedy-nbv``, ``lawnmower``, ``explore-then-track``, ``placeholder``);
- ``package.module:Attribute``, imported with :func:`importlib.import_module`;
  ``Attribute`` may be dotted (``module:Class.factory``);
- a name registered under the entry-point group :data:`ENTRY_POINT_GROUP`
  (``jet_mj.planners``) by an installed distribution, for instance in its
  ``pyproject.toml``::

      [project.entry-points."jet_mj.planners"]
      my_planner = "my_planner.planner:MyPlanner"

A bundled name wins over an entry point of the same name; a spec with a colon
is always an import path.

What the spec points at is one of:

- a class with a classmethod ``from_scenario(scenario, *, path_workers=1)``;
- a class without one, constructed as ``cls(scenario)``;
- a factory function ``f(scenario, *, path_workers=1)``.

``path_workers`` is passed only when the callable takes it (or ``**kwargs``).
The object built must satisfy :class:`jet_mj.planning.base.Planner`: a ``name``
string and callable ``plan`` and ``summary``. ``close()``, if it has one, is
called when the episode ends.

Every failure (module not found, attribute missing, not a Planner) raises
:class:`PlannerSpecError`, a :class:`~jet_mj.scenario.ScenarioError` whose
message is one line naming the spec and the reason; the command line turns it
into exit code 2. Naming a module runs its code: a scenario file that names an
import path is as trusted as that module.
"""

from __future__ import annotations

import difflib
import importlib
import inspect
from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from jet_mj.planning.base import Planner
from jet_mj.planning.baselines import SweepPlanner
from jet_mj.planning.jet import JetPlanner
from jet_mj.planning.placeholder import CirclePlanner
from jet_mj.scenario import PLANNERS, Scenario, ScenarioError

ENTRY_POINT_GROUP = "jet_mj.planners"

PlannerFactory = Callable[..., Planner]
"""``factory(scenario, *, path_workers=1) -> Planner``."""


class PlannerSpecError(ScenarioError):
    """A planner spec names nothing importable, or something that is not a Planner."""


def _fail(spec: str, why: str) -> PlannerSpecError:
    return PlannerSpecError(f"planner.name = {spec!r}: {why}")


BUNDLED: dict[str, PlannerFactory] = {
    "jet": lambda s, *, path_workers=1: JetPlanner(s, path_workers=path_workers),
    "greedy-nbv": lambda s, *, path_workers=1: JetPlanner(s, greedy=True,
                                                          path_workers=path_workers),
    "lawnmower": lambda s, *, path_workers=1: SweepPlanner(s, explore_first=False),
    "explore-then-track": lambda s, *, path_workers=1: SweepPlanner(s, explore_first=True),
    "placeholder": lambda s, *, path_workers=1: CirclePlanner(s),
}


def installed_planners() -> dict[str, EntryPoint]:
    """The entry points of :data:`ENTRY_POINT_GROUP`, by name (the first of a name wins)."""
    found: dict[str, EntryPoint] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return found


def _import(spec: str, module: str) -> Any:
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        missing = exc.name or ""
        if missing == module or module.startswith(missing + "."):
            raise _fail(spec, f"module {missing!r} not found (is its package installed, "
                              "or on PYTHONPATH?)") from None
        raise _fail(spec, f"importing {module!r} failed: {exc}") from None
    except Exception as exc:  # the user's module is broken: bad input, not our bug
        raise _fail(spec, f"importing {module!r} raised {type(exc).__name__}: {exc}") from None


def _attribute(spec: str, module: Any, path: str) -> Any:
    obj = module
    for part in path.split("."):
        if not hasattr(obj, part):
            names = [n for n in dir(obj) if not n.startswith("_")]
            close = difflib.get_close_matches(part, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise _fail(spec, f"{getattr(obj, '__name__', type(obj).__name__)!r} has no "
                              f"attribute {part!r}{hint}")
        obj = getattr(obj, part)
    return obj


def _missing_methods(obj: Any) -> list[str]:
    return [m for m in ("plan", "summary") if not callable(getattr(obj, m, None))]


def _takes_path_workers(fn: Callable[..., Any]) -> bool:
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == "path_workers" or p.kind is inspect.Parameter.VAR_KEYWORD
               for p in params)


def _factory(spec: str, obj: Any) -> PlannerFactory:
    """The factory for what ``spec`` points at, checked as far as it can be unbuilt."""
    if inspect.isclass(obj):
        missing = _missing_methods(obj)
        if missing:
            raise _fail(spec, f"class {obj.__name__} is not a Planner (no "
                              f"{' or '.join(missing)} method)")
        build = getattr(obj, "from_scenario", obj)
    elif callable(obj):
        build = obj
    else:
        raise _fail(spec, f"is a {type(obj).__name__}, not a Planner class or factory function")
    pass_workers = _takes_path_workers(build)

    def factory(scenario: Scenario, *, path_workers: int = 1) -> Planner:
        planner = build(scenario, path_workers=path_workers) if pass_workers else \
            build(scenario)
        missing = _missing_methods(planner)
        if not isinstance(getattr(planner, "name", None), str):
            missing.insert(0, "name string")
        if missing:
            raise _fail(spec, f"built a {type(planner).__name__}, which is not a Planner "
                              f"(no {', '.join(missing)})")
        return planner

    return factory


def _unknown(spec: str) -> PlannerSpecError:
    installed = sorted(installed_planners())
    close = difflib.get_close_matches(spec, [*PLANNERS, *installed], n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return _fail(spec, f"unknown planner, choose from {list(PLANNERS)}, an entry point of "
                       f"{ENTRY_POINT_GROUP} {installed} or package.module:ClassName" + hint)


def resolve_planner(spec: str) -> PlannerFactory:
    """The factory that ``spec`` names.

    Parameters
    ----------
    spec : a bundled name, ``package.module:Attribute`` or an entry-point name.

    Returns
    -------
    ``factory(scenario, *, path_workers=1) -> Planner``; it raises
    :class:`PlannerSpecError` if what it builds is not a Planner.

    Raises
    ------
    PlannerSpecError : the module is not found, the attribute is missing, the
        object is not a Planner class or factory, or the name is unknown.
    """
    if spec in BUNDLED:
        return BUNDLED[spec]
    if ":" in spec:
        module, _, path = spec.partition(":")
        return _factory(spec, _attribute(spec, _import(spec, module), path))
    ep = installed_planners().get(spec)
    if ep is None:
        raise _unknown(spec)
    module, _, path = ep.value.partition(":")
    where = f"entry point {ep.name} = {ep.value!r}"
    try:
        mod = _import(spec, module.strip())
        obj = _attribute(spec, mod, path.strip()) if path.strip() else mod
    except PlannerSpecError as exc:
        raise PlannerSpecError(f"{exc} ({where})") from None
    return _factory(spec, obj)


def check_planner_spec(spec: str) -> None:
    """Raise :class:`PlannerSpecError` now if ``spec`` cannot give a planner."""
    resolve_planner(spec)


def make_planner(scenario: Scenario, *, path_workers: int = 1) -> Planner:
    """The planner ``scenario.planner.name`` names, built for ``scenario``.

    ``path_workers`` spreads JET's per-robot path solves over that many processes
    (:mod:`jet_mj.planning.path_pool`); the other bundled planners ignore it, and
    an outside planner gets it if its factory takes it.
    """
    return resolve_planner(scenario.planner.name)(scenario, path_workers=path_workers)
