"""The edge of existence of steady states: the membrane's locator (:mod:`.membrane`), the coupled wall's
continuation (:mod:`.coupled`), :func:`~beadflow.model.edge.limit.existence_limit` and the edges a solver
classifies points by (:mod:`.limit`), and the cache a solver keeps them in (:mod:`.cache`)."""
