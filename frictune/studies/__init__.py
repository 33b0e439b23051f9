"""Many designs or cases at once: robustness studies (Monte Carlo or grid, resumable,
:mod:`.study`: the design and its run; :mod:`.execution`, :mod:`.store`, :mod:`.results`:
how a chunk runs, the resumable file, the results) and the whole pipeline on shipped data (:mod:`.demo`).
"""
