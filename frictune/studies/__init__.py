"""Many designs or cases at once: robustness studies (Monte Carlo or grid, resumable,
:mod:`.study`) and the whole pipeline on shipped data (:mod:`.demo`).
"""
