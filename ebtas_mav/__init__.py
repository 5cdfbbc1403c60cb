"""ebtas-mav: the EBTAS multi-UAV patrol planner (kept light: importing it does not load cvxpy)."""
__version__ = "0.1.0"
