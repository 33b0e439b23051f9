"""Friction and inertia identification (``frictune.identify``).

Static fits from steady-state (velocity, torque) pairs and dynamic fits from time series
by multiple shooting, both as CasADi NLPs solved by IPOPT.
"""
