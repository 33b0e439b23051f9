"""Static friction identification from steady-state points: the fit and the checks of its
data and result (:mod:`.fit`: :func:`~frictune.identify.static.fit.fit_static`), the
residuals as a CasADi graph (:mod:`.model`), the bounded Newton/LM solver (:mod:`.solver`),
the result and its report (:mod:`.result`), its figure (:mod:`.plot`) and the command
``frictune identify static`` (:mod:`.cli`).
"""
