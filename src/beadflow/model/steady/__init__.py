"""The steady reduced model: the solver (:mod:`.solver`: ``SteadySolver``, ``solve``), the routing of points
(:mod:`.route`), the methods (:mod:`.rigid`, :mod:`.kirchhoff`, :mod:`.uform` on the system of
:mod:`.usystem`, :mod:`.newton_fd`), their common result (:mod:`.methods`) and the profiles' diagnostics
(:mod:`.diagnostics`). The package itself imports nothing, so that :mod:`beadflow.model.edge` can use
:mod:`.usystem` without importing the solver."""
