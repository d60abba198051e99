"""formfly: fuel-optimal formation initialization with a body-fixed thruster.

Implements and extends Wu, Cao, Xing, Zheng & Zhang, "Relative motion coupled control for
formation flying spacecraft via convex optimization", Aerospace Science and Technology 14 (2010)
415–428.

Data flow: scenario → orbit geometry → dynamics → guidance → attitude → closed loop → studies.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

from formfly.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario

if TYPE_CHECKING:  # the names below load on first use: CVXPY alone takes over a second
    from formfly.formation_loop import plan_formation, simulate_formation
    from formfly.geometry import Formation, KeplerOrbit
    from formfly.guidance import Plan, PlanOptions, plan
    from formfly.guidance.planner import Planner
    from formfly.propagate import propagate_coupled, propagate_relative

#: Public names and the module each is loaded from on first use (PEP 562): importing a light
#: part, e.g. ``formfly.core.orbit``, does not load the planner and CVXPY.
_LAZY = {
    "Formation": "formfly.geometry",
    "KeplerOrbit": "formfly.geometry",
    "Plan": "formfly.guidance",
    "PlanOptions": "formfly.guidance",
    "plan": "formfly.guidance",
    "Planner": "formfly.guidance.planner",
    "plan_formation": "formfly.formation_loop",
    "simulate_formation": "formfly.formation_loop",
    "propagate_coupled": "formfly.propagate",
    "propagate_relative": "formfly.propagate",
}
_SUBPACKAGES = {"core", "guidance", "attitude", "simulation", "studies", "montecarlo", "figures"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
    elif name in _SUBPACKAGES:
        value = import_module(f"formfly.{name}")
    else:
        raise AttributeError(f"module 'formfly' has no attribute {name!r}")
    globals()[name] = value
    return value


__version__ = "0.1.0"

__all__ = [
    "Formation",
    "KeplerOrbit",
    "Plan",
    "PlanOptions",
    "Planner",
    "Scenario",
    "ScenarioError",
    "__version__",
    "builtin_scenarios",
    "load_scenario",
    "plan",
    "plan_formation",
    "propagate_coupled",
    "propagate_relative",
    "simulate_formation",
]
