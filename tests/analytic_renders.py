"""A stand-in for a family's renders in the fitting tests: an analytic log-likelihood of the
unit-box point and the render seed, in place of ``ForwardModel.score`` (no tracing)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import SimpleNamespace

import numpy as np

from acquisition.shape import ShapeClass
from fitting.likelihood import LikelihoodResult
from fitting.optimise import ForwardModel


class AnalyticRenders(ABC):
    """Scores ``value(unit, seed)`` for a :class:`ForwardModel`'s family, counting renders.

    ``calls`` records (unit point, photons, seed, weighted) of every score; subclasses define
    :meth:`value`. The render a score returns carries its ``unit`` point and ``seed``.
    """

    def __init__(self, model: ForwardModel):
        self.model = model
        self.calls = []

    @abstractmethod
    def value(self, unit, seed) -> float:
        """The log-likelihood of a render at the unit-box point ``unit`` on ``seed``."""

    def score(self, values, photons, seed, weighted=True):
        unit = self.model.family.to_unit(values)
        self.calls.append((unit, photons, seed, weighted))
        self.model.renders += 1
        value = self.value(unit, seed)
        return (LikelihoodResult(log_likelihood=value, scale=1.0, chi2=-2 * value, n_pixels=1000),
                SimpleNamespace(skipped=(), unit=unit, seed=seed))

    def install(self, monkeypatch) -> None:
        """Put :meth:`score` in the model's place, and a shape class for its renders: "unknown" (no glow)."""
        monkeypatch.setattr(self.model, "score", self.score)
        monkeypatch.setattr(self.model, "shape", lambda render: ShapeClass("unknown", 0.5, None, []))


class MeanCosineRidge(AnalyticRenders, ABC):
    """A two-component (``hg+hg``) log-likelihood in shape, soap_mix's: sharp across C-bar, a long
    shallow ridge along which C-bar stays put (the truth 690 in log L above a fit 0.06 off in D_C
    at 1.92M photons); subclasses add their renders' noise in :meth:`value`."""

    TOP = np.array([0.36, 0.37, 0.6])  # appearance coordinates: C-bar, g_b's and w's unit coordinates
    ACROSS, ALONG = 4.0e6, 2.0e4

    def below_top(self, unit) -> float:
        """The noise-free log-likelihood at ``unit`` less the top's (<= 0)."""
        offset = self.model.family.appearance_from_unit(np.asarray(unit, dtype=float)) - self.TOP
        return -self.ACROSS * offset[0] ** 2 - self.ALONG * float(offset[1:] @ offset[1:])


def patch_every_forward_model(monkeypatch, log_likelihood) -> None:
    """Score every :class:`ForwardModel` (those a function builds itself, as ``sample_posterior`` does) by
    ``log_likelihood(values, seed)`` of the natural parameter values, counting renders; no render is returned."""

    def score(self, values, photons, seed, weighted=True):
        value = float(log_likelihood(values, seed))
        self.renders += 1
        return LikelihoodResult(log_likelihood=value, scale=1.0, chi2=-2.0 * value, n_pixels=1000,
                                nuisance=(0.0,)), None

    monkeypatch.setattr(ForwardModel, "score", score)
