"""formfly: fuel-optimal formation initialization with a body-fixed thruster.

Implements and extends Wu, Cao, Xing, Zheng & Zhang, "Relative motion coupled control for
formation flying spacecraft via convex optimization", Aerospace Science and Technology 14 (2010)
415–428.

Data flow: scenario → orbit geometry → dynamics → guidance → attitude → closed loop → studies.
"""

from formfly.geometry import Formation, KeplerOrbit
from formfly.guidance import Plan, PlanOptions, plan
from formfly.guidance.planner import Planner
from formfly.propagate import propagate_coupled, propagate_relative
from formfly.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario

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
    "propagate_coupled",
    "propagate_relative",
]
