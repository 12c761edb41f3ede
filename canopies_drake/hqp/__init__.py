"""Numeric core (numpy, no diagram): tasks, hierarchy and the strict-priority HQP cascade of
Section 3.3, Eq. (10). The solver API is re-exported here."""

from canopies_drake.hqp.solver import HierarchicalQP, HQPSolution, HQPStatus, Level, LevelStatus

__all__ = ["HQPSolution", "HQPStatus", "HierarchicalQP", "Level", "LevelStatus"]
