"""How the loop moves: the exact event-driven simulator (:mod:`.simulate`, scipy reference)
and its compiled twin (:mod:`.engine`, numba, with the :mod:`.dop853` tableau), the
vectorised first-order batch simulator (:mod:`.batch`), their result objects
(:mod:`.results`) and the step-response metrics (:mod:`.metrics`).
"""
