"""Robust gain tuning over inertia (and friction) uncertainty sets (``frictune.tune``)."""
