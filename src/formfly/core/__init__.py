"""Pure functions on plain arrays: attitude algebra, orbit geometry, equations of motion.

Each function states its units, the equation it implements (Wu et al. 2010, Eq. n, or a
textbook) and broadcasts over leading array dimensions. The object layer (geometry, propagate,
guidance, ...) composes them.
"""

from formfly.core import atmosphere, attitude, dynamics, orbit, thrust

__all__ = ["atmosphere", "attitude", "dynamics", "orbit", "thrust"]
