"""How the NLP is solved until the answer is verified: verification in the loop
(:mod:`.refine`), the worst case between grid inertias (:mod:`.search`), and what
is achievable when a request is not (:mod:`.frontier`).
"""
