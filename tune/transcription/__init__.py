"""How a :class:`~frictune.tune.problem.TuneProblem` becomes one NLP: where every variable
and row lives (:mod:`.layout`), the multiple-shooting transcription and its solve
stages (:mod:`.nlp`), the exact derivatives from per-interval blocks
(:mod:`.derivatives`).
"""
