"""Progress of a fit as ``progress(done, total)`` in model evaluations, for a live bar.

The chi-square scan's share is known (one vectorised evaluation per ``Phi`` row of the grid);
Levenberg-Marquardt, the profile intervals and the sampler stop when they are done, so their shares of
``total`` start as typical counts (:data:`PLAN_FIT`, :data:`PLAN_PROFILE`) that grow while a phase needs
more and are dropped when it needs fewer. ``done`` counts real evaluations and never decreases,
``total`` never falls below it, and the last report has ``done == total``.
"""
from __future__ import annotations

from contextlib import contextmanager

#: Typical model evaluations of the Levenberg-Marquardt fit (the example needs about 10).
PLAN_FIT = 20
#: Typical model evaluations of one profile (one parameter, one side, one level; the example needs about 3).
PLAN_PROFILE = 3


class FitProgress:
    """Counts the model evaluations of a fit against a plan per phase and reports ``(done, total)``.

    Parameters
    ----------
    callback : callable or None
        ``callback(done, total)``; None counts without reporting.
    plan : dict
        Planned evaluations per phase, ``{name: count}``.
    """

    def __init__(self, callback, plan: dict):
        self.callback = callback
        self.plan = dict(plan)
        self.done = 0
        self.total = sum(self.plan.values())
        self._left = 0

    @contextmanager
    def phase(self, name: str):
        """Count the evaluations of phase ``name``; at its end its unused plan leaves ``total``."""
        self._left = self.plan.pop(name, 0)
        try:
            yield self
        finally:
            self.total -= self._left
            self._left = 0
            self.report()

    def tick(self, *_args, **_kwargs) -> None:
        """One model evaluation (the signature of lmfit's ``iter_cb``; returns None, so never aborts)."""
        self.done += 1
        if self._left > 0:
            self._left -= 1
        else:
            self.total += 1
        self.report()

    def report(self) -> None:
        if self.callback is not None:
            self.callback(self.done, self.total)


__all__ = ["FitProgress", "PLAN_FIT", "PLAN_PROFILE"]
