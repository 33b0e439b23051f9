"""Measurements from files: steady-state (velocity, torque) points for a static fit
(:mod:`.steady`: CSV tables, the EPOS recorder, EMPS plateaus, the checked ``.mat``
reader), time-series records for a dynamic fit (:mod:`.timeseries`), and EMPS-like
synthetic records with exact stick-slip (:mod:`.synthetic`).
"""
