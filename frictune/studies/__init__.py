"""Many designs or cases at once: robustness studies (Monte Carlo or grid, resumable,
:mod:`.study`: the design; :mod:`.execution`, :mod:`.store`, :mod:`.results`: running it,
its resumable file, its results) and the whole pipeline on shipped data (:mod:`.demo`).
"""
