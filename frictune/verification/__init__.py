"""Verdicts that hold over a whole inertia interval without simulating it: the exact
stability certificate of the linearised loop (:mod:`.certificate`). The simulators
that verification runs are :mod:`frictune.simulation`; the tuning's check of its
own answer is :mod:`frictune.tune.verify`.
"""
