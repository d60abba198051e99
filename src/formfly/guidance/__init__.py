"""Guidance: the fuel-optimal SOCP plan (Wu et al. 2010, §3.1; docs/guide.md, "The plan").

:func:`plan` is the entry point; :mod:`~formfly.guidance.discretize` (exact discretization and
condensing), :mod:`~formfly.guidance.program` (formulation, scaling, solvers) and
:mod:`~formfly.guidance.planner` (successive linearization, measurement, infeasibility) are its
steps.
"""

from formfly.guidance.planner import Plan, PlanOptions, plan

__all__ = ["Plan", "PlanOptions", "plan"]
