"""Which family wins: fits across families, ranked by an information criterion.

Each family is fitted (``fitting.optimise.fit_family``) and ranked by the
Bayesian information criterion

    BIC = -2 log L_max + k log n     (k parameters + 1 exposure scale, n pixels),

whose difference approximates -2 log of the Bayes factor between two
families [Schwarz1978]_ (``evidence`` below is -BIC / 2, an approximate log
evidence). The data tell two families apart when their BIC differs by more
than 10 ("very strong" on the Kass-Raftery scale [KassRaftery1995]_);
families within 10 of the winner are reported as indistinguishable from it,
which is how degenerate families (Fig. 1a: different phase functions, one
appearance) show. The log-likelihoods come from renders, so a BIC difference
has a Monte Carlo error too (``delta_bic_stderr``: twice the two families'
``log_likelihood_stderr`` in quadrature; their verification renders share a
seed, but their errors were measured to be uncorrelated); a family is
indistinguishable from the winner while its difference is under 10 plus
twice that error. The winner is the BIC leader or, among the families of its forward-lobe kind
the data cannot tell from it and ahead of every family of the other kind, the one with the fewest
parameters (:func:`_chosen`). Only the winner is polished (``fitting.optimise``, stage 3)
when its renders were too noisy for the data, and the rivals its polish could
have beaten unfairly (:func:`_polish_contenders`). Families still too close
to call after that, where refining could change the winner (:func:`_undecided`), are verified
again with 4x the photons, with the winner
(``REFINE_ROUNDS`` times at most; a new winner is polished in turn), so the
verification's photons go where the ranking needs them: a clear winner costs
one 16x render per family (and one more where its error is over the target of
``fitting.optimise.verify_quietly``: sharp glows). (Refined before the polish, the pre-polish ranking's
close families were refined for nothing: the polish's gain, 2,000-5,000 in
log L on the soap benchmark truth, separated them anyway; 11 s of 79.) Up to 256x
``FitSettings.photons`` (the 16x verification to 64x, then 256x: two refinements of each member of a
close call, only those whose halved errors would decide it where some would, :func:`_to_refine`) because a sharp HG lobe's renders are far noisier than a vMF
lobe's of the same mean cosine (the next-event deposits go as the phase function's peak, and
HG's at g 0.95 is 15x vMF's at kappa 25). Measured on the ``wax_mix`` sample (truth
``0.9*vmf:25+0.1*hg:-0.3``), jackknife errors of log L over three seeds at 0.48M / 1.92M /
7.68M photons: the truth 2,400-4,200 / 490-820 / 150-260, ``0.93*hg:0.92+0.07*hg:-0.3``
6,300-7,800 / 1,500-2,600 / 440-570, ``0.88*hg:0.95+0.12*iso`` 9,200-20,800 / 3,500-6,200 /
630-750 (seed-to-seed spread 10,800 at 0.48M): one 16x verification left the HG-forward
families' BIC differences thousands wide, and the luckiest of them led (the wrong kind won).

A close call between families of the two forward kinds (HG or vMF) that answer alike (C-bar within
``ALIKE_MEAN_COSINE``, D_C within ``ALIKE_D_C``, their renders' glows of one shape class:
:func:`_alike`) is not refined: the simpler is named (:func:`_chosen`) and the other reported as
indistinguishable (``FitReport.alike``). Refining could tell the two phase functions apart, not
their appearance (Fig. 1a): on the soap benchmark truth ``hg`` and its mimic ``vmf+vmf`` took 46-69 s
of 163-186 s to tell apart, by 577-945 in BIC.

Every two-component family holds its forward lobe alone at ``w = 1`` (``Family.nested_lobe``),
so its maximum likelihood is at least the lobe's. The single lobes' global stages run first and a
two-component family's starts at its lobe's optimum (the first point of CRS2's population,
``Family.values_at_nested``), and a family whose search still ends below its lobe is reported
at the lobe's optimum (:func:`_nested_floor`). Measured on the 256 x 256 soap benchmark truth
(``hg:0.5``) before both: the global searches of ``hg+hg`` and ``vmf+vmf`` ended on their bounds
(w 0.5, g 0.98 / kappa 150), ``hg+hg`` was reported 95,800 and ``vmf+iso`` 7,170,000 in BIC behind
the ``hg`` they contain, and ``vmf+vmf``, started at ``vmf``'s optimum, turned out the closest rival
of the other kind (0.81 ``vmf:2.57`` + 0.19 ``vmf:-0.07``, 360 in log L behind ``hg`` polished).

The local stages are a race (:func:`_race`): every family's global stage runs first and its optimum
is verified with 4x the photons; then the local stages run best first. A two-component family
whose global optimum is its lobe alone (second share under ``COLLAPSED_SHARE``) or scores no higher
than its lobe's on their verifications (its search found no mixture better, :func:`_collapsed`) is
not refined: its local stage would refine the lobe, which the lobe's own does, and it is reported
at the lobe's optimum. A family whose global optimum trails the best
refined one by more than twice the largest gain any local stage made (plus four standard errors),
after three were refined, is not refined either: it cannot win. Where only the four standard
errors keep it in and half of them would not, its optimum is verified again with 4x the photons
first (a bad fit's verification is noisy: its residuals are large). A refined family's verification
gets its second, quieter render (``fitting.optimise.quieter_verification``) only while it could lead
(:func:`_could_lead`, ``RACE_QUIET_STDERRS``). Measured on the soap truth:
four of the six two-component families (``vmf+iso``, ``hg+hg``, ``vmf+hg``, ``hg+vmf``) collapsed
onto their lobes; refined, their local stages had taken 27 s of a 171 s run and all four
ended below their lobes' fits.

The winner's shape class must agree with the contours': the winner predicts the class of its
own render's glow (:func:`predicted_shape`: a forward vMF lobe can make an apple, and a backward
share can fill its trough in); a disagreement is reported, not hidden.

.. [Schwarz1978] G. Schwarz, "Estimating the dimension of a model", Ann.
   Statist. 6(2), 1978.
.. [KassRaftery1995] R. E. Kass and A. E. Raftery, "Bayes factors", J. Amer.
   Statist. Assoc. 90(430), 1995.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import numpy as np

from acquisition.measurement import Measurement
from acquisition.shape import ShapeClass, classify_contours
from renderer.phase.families import FAMILIES, Family, family
from fitting.optimise import (POLISH_TARGET_SHARE, VERIFICATION_KEYS, VERIFY_MAX_PHOTONS_FACTOR,
                              VERIFY_PHOTONS_FACTOR, VERIFY_SEED_OFFSET, FitResult, FitSettings, ForwardModel,
                              continue_fit, fit_family, global_fit, nested_start, polish_fit, quieter_verification,
                              refine_nested_lobe, refine_verification, screened)

__all__ = ["FitReport", "fit_families", "predicted_shape", "DISTINGUISHABLE_BIC", "REFINE_ROUNDS", "REFINE_WORTH_SHARE",
           "RACE_MIN_REFINED", "RACE_GAIN_FACTOR", "RACE_QUIET_STDERRS", "COLLAPSED_SHARE", "POLISH_RIVALS_PER_KIND",
           "RIVAL_SCOUT_SHARE", "ALIKE_MEAN_COSINE", "ALIKE_D_C"]

#: BIC difference above which the data tell two families apart.
DISTINGUISHABLE_BIC = 10.0
#: Rounds of 4x re-verification of the families too close to call (module docstring): enough for
#: both members of a close call to reach the verification's cap (16x to 256x the photons) one at a
#: time (:func:`_to_refine`). With 2, the soap benchmark truth's close call ``hg`` / ``vmf+vmf`` was
#: left indistinguishable where refining both twice had told them apart.
REFINE_ROUNDS = 4
#: A close call's member is refined with the other when it removes at least this share of the
#: difference's variance per photon that the other does (:func:`_to_refine`): below it, refining
#: it costs over twice the photons per unit of variance removed.
REFINE_WORTH_SHARE = 0.5
#: The race of the local stages (module docstring, :func:`_race`): families refined before any is
#: skipped, and the multiple of the largest local gain seen that a global optimum may trail by.
RACE_MIN_REFINED = 3
RACE_GAIN_FACTOR = 2.0
#: A refined family's verification is rendered again with more photons when its error is over the
#: target (``fitting.optimise.quieter_verification``) only while it trails the race's best by at most
#: this many standard errors of the difference (:func:`_could_lead`): a family further behind is ranked
#: behind at either precision, and a close call is refined later anyway (:func:`_undecided`).
#: Measured on the 256 x 256 soap benchmark truth (``hg:0.5``): ``vmf``, 6,500 in log L behind
#: ``hg`` (errors 1,500 and 370 at 480k photons), took a 1.92M-photon render (3.8 s of 59-91 s).
RACE_QUIET_STDERRS = 2.0
#: Families of the other forward kind than the winner's polished as its rivals, at most
#: (:func:`_polish_contenders`). 1: with 2, the 256 x 256 soap benchmark truth's all-families run
#: took 198 s against 109 s (a second HG rival, ``hg+iso``, polished for nothing, and the
#: refinements that followed), and on wax_mix no rival was polished either way.
POLISH_RIVALS_PER_KIND = 1
#: A rival's polish scouts first at this multiple of the polish's target render noise (a quarter of
#: its photons, :func:`_scouted_polish`).
RIVAL_SCOUT_SHARE = 4.0
#: Two fits of different forward-lobe kinds answer alike (:func:`_alike`) when their C-bar and D_C
#: differ by at most these and their glows have one shape class: the kind question (teardrop or
#: apple, Sec. 3.2) then has one answer, and the appearance space (Sec. 7.1) one point to the
#: accuracy a fit is held to (|C-bar - truth| <= 0.02, |D_C - truth| <= 0.05). The tolerances are
#: those targets less the fit's own largest errors at the default budget (C-bar 0.005, D_C 0.02:
#: ``benchmarks/results/fit.md``), so naming the simpler of two such fits keeps the answer within the
#: targets whenever the other was. Measured on the 256 x 256 soap benchmark truth (``hg:0.5``): the
#: polished ``vmf+vmf`` (0.80 ``vmf:2.58`` + 0.20 ``vmf:-0.06``; 0.88 ``vmf:2.53`` + 0.12 ``vmf:-1.42``)
#: against ``hg`` C-bar 0.0037 / 0.0062 and D_C 0.027 / 0.0005 apart, both teardrops; told apart only
#: by refining both to 7.68M photons (945 +- 159 and 577 +- 124 in BIC behind), 46-69 s of 163-186 s.
ALIKE_MEAN_COSINE = 0.015
ALIKE_D_C = 0.03
#: A two-component family whose global optimum gives its second component at most this weight has
#: collapsed onto its nested lobe; the race does not refine it (:func:`_race`, :func:`_collapsed`).
COLLAPSED_SHARE = 1e-3


@dataclass
class FitReport:
    """Fits of several families to one measurement, ranked.

    Attributes
    ----------
    best : dict
        The winner (the BIC leader, or the simplest family of its forward-lobe kind that the data
        cannot tell from it: :func:`_chosen`): ``family``, ``phase``, ``mean_cosine``, ``D_C``, ``C2``,
        ``parameters`` and ``estimate`` ("optimum": the optimiser's; a posterior,
        when sampled, makes them its median and keeps the optimum under ``optimum``);
        ``entry_px`` (photo pixels), ``entry_source`` ("fit" when the fit moved a measured
        entry point, else the registration's source) and ``entry_shift_px`` (:func:`fitted_entry`).
    families : list of dict
        One entry per family: its :class:`FitResult` fields plus ``bic``,
        ``evidence`` (-BIC/2), ``delta_bic`` to the winner and its Monte Carlo
        standard error ``delta_bic_stderr``.
    indistinguishable : list of str
        Families within ``DISTINGUISHABLE_BIC`` plus twice ``delta_bic_stderr`` of the BIC leader,
        and the leader itself when it is not the winner. Those of the other forward kind that
        answer alike the winner (:attr:`alike`) were not refined: more photons might tell them apart.
    shape_class : str or None
        The contours' class, when given.
    predicted_shape_class : str
        The class of the winner's glow: its render's back trough (:func:`predicted_shape`).
    shape_agrees : bool or None
    timings : dict
        Seconds per family and in total.
    predicted_shape : dict
        The prediction's ``confidence`` and ``back_trough`` (``acquisition.shape.ShapeClass``).
    """

    best: dict
    families: list
    indistinguishable: list
    shape_class: str | None
    predicted_shape_class: str
    shape_agrees: bool | None
    timings: dict = field(default_factory=dict)
    predicted_shape: dict = field(default_factory=dict)

    @property
    def not_refined(self) -> list:
        """Families the race left at their global optimum (:func:`_race`)."""
        return [e["family"] for e in self.families if e.get("status", {}).get("local", {}).get("skipped")]

    @property
    def at_nested_lobe(self) -> dict:
        """Families reported at their nested lobe's optimum (:func:`_nested_floor`): family -> lobe."""
        return {e["family"]: e["status"]["nested_floor"]["lobe"] for e in self.families
                if "nested_floor" in e.get("status", {})}

    @property
    def alike(self) -> list:
        """Indistinguishable families of the winner's other forward kind that answer alike (:func:`_alike`).

        Their close calls with the winner were not refined (:func:`_undecided`): more photons could
        tell the two phase functions apart, not their appearance or shape class.
        """
        best = next((e for e in self.families if e["family"] == self.best["family"]), None)
        if best is None:
            return []
        return [e["family"] for e in self.families if e["family"] in self.indistinguishable
                and e.get("has_vmf_forward_lobe") != best.get("has_vmf_forward_lobe") and _alike(e, best)]

    @property
    def noisy_best(self) -> float | None:
        """The winner's render-noise share after its polish, when still over ``POLISH_TARGET_SHARE``.

        Then the polish reached its photon cap with renders noisier than the data, and the best
        fit's C-bar and D_C may be off by more than the data's noise (more photons,
        ``FitSettings.photons``, fix it); None otherwise. A polish by response surfaces (after
        screening, ``fitting.optimise.response_surface_polish``) is not flagged: its end point is
        a quadratic's maximum through 8 d + 5 renders per round on fresh seeds, not one render's,
        and its renders are meant to be noisier than the data.
        """
        for entry in self.families:
            if entry["family"] == self.best["family"]:
                status = entry.get("status", {})
                if status.get("polish", {}).get("method") == "response_surface":
                    return None
                share = status.get("polish_share")
                if share is not None and share > POLISH_TARGET_SHARE:
                    return float(share)
        return None

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "FitReport":
        return cls(**json.loads(text))


def fit_families(measurement: Measurement, names: list[str] | None = None, fit_medium: bool = False,
                 settings: FitSettings | None = None, shape_class: str | None = None,
                 progress: Callable[[dict], None] | None = None) -> FitReport:
    """Fit each family in ``names`` (default: all) and rank them by BIC."""
    names = list(names or FAMILIES)
    started = time.perf_counter()
    n_pixels = int(measurement.valid.sum())
    families, results = {}, {}

    def stage_progress(name):
        return lambda info: progress({"family": name, **info}) if progress is not None else None

    for name in names:
        families[name] = family(name, fit_medium=fit_medium)
    # single lobes first: a two-component family's global search starts at its lobe's optimum
    order = sorted(names, key=lambda name: families[name].nested_lobe is not None)
    if len(names) <= RACE_MIN_REFINED:  # the race could skip none: no global verification renders
        for name in order:
            results[name] = fit_family(measurement, families[name], settings, progress=stage_progress(name),
                                       polish=False, start=_nested_start(families, results, name))
    else:
        starts, refined = {}, {}
        for name in order:
            starts[name] = global_fit(measurement, families[name], settings, progress=stage_progress(name),
                                      start=_nested_start(families, {**starts, **refined}, name))
            if any(families[other].nested_lobe == name for other in names):
                # a mixture starts from its lobe's local stage where that runs one (the medium fitted)
                lobe = refine_nested_lobe(measurement, families[name], starts[name], settings, stage_progress(name))
                if lobe is not None:
                    refined[name] = lobe
        results = _race(measurement, families, {name: starts[name] for name in names}, settings,
                        stage_progress, refined)
    entries = _ranked(results, families, n_pixels)
    entries = _polish_contenders(measurement, families, results, entries, settings, n_pixels, progress)
    refine_cap = VERIFY_MAX_PHOTONS_FACTOR * (settings or FitSettings()).photons
    for _ in range(REFINE_ROUNDS):
        close = _undecided(entries, families)
        if not close:
            break
        for name in _to_refine(entries, families, close, results, refine_cap):
            if progress is not None:
                progress({"family": name, "stage": "verification", "nfev": results[name].nfev,
                          "best_log_likelihood": results[name].log_likelihood})
            results[name] = refine_verification(measurement, families[name], results[name])
        entries = _ranked(results, families, n_pixels)
        # a new winner is polished too (the polished ones are not polished again)
        entries = _polish_contenders(measurement, families, results, entries, settings, n_pixels, progress)
    winner = _chosen(entries, families)
    predicted = predicted_shape(measurement, families[winner["family"]], winner, settings)
    agrees = None if shape_class in (None, "unknown") else (shape_class == predicted.shape_class)
    return FitReport(
        best={**{k: winner[k] for k in ("family", "phase", "mean_cosine", "D_C", "C2", "parameters")},
              "estimate": "optimum", **fitted_entry(measurement, winner)},
        families=entries,
        indistinguishable=[e["family"] for e in _indistinguishable(entries, winner)],
        shape_class=shape_class, predicted_shape_class=predicted.shape_class, shape_agrees=agrees,
        predicted_shape={"confidence": predicted.confidence, "back_trough": predicted.back_trough},
        timings={"total_seconds": time.perf_counter() - started,
                 **{e["family"]: e["seconds"] for e in entries}},
    )


def predicted_shape(measurement: Measurement, fam: Family, entry: dict,
                    settings: FitSettings | None = None) -> ShapeClass:
    """The shape class of the glow that ``entry``'s phase function makes: its render's back trough.

    ``fitting.optimise.ForwardModel.shape`` of the entry's verification render, which the verification
    recorded (``status["predicted_shape"]``); an entry without one (a fit never verified, or given
    by its parameters alone) is rendered with ``VERIFY_PHOTONS_FACTOR`` x ``FitSettings.photons``
    on the verification's seed. A forward vMF lobe *can* give an apple (Sec. 3.2) but need not:
    mixed with a backward lobe the trough fills in. Measured: the ``wax_mix`` sample
    (``0.9*vmf:25+0.1*hg:-0.3``) has no trough (teardrop, confidence 0.88), which a rule by family
    ("apple" for every forward vMF lobe) called a disagreement when its true family won.
    """
    recorded = entry.get("status", {}).get("predicted_shape")
    if recorded is not None:
        return classify_contours([], recorded["back_trough"])
    settings = settings or FitSettings()
    model = ForwardModel(measurement, fam)
    values = np.array([entry["parameters"][n] for n in fam.names])
    return model.shape(model.render(values, VERIFY_PHOTONS_FACTOR * settings.photons,
                                    settings.seed + VERIFY_SEED_OFFSET))


def _nested_start(families: dict, results: dict, name: str):
    """Natural values of ``name`` at its nested lobe's result (``Family.values_at_nested``), or None."""
    lobe = families[name].nested_lobe
    if lobe is None or lobe not in results:
        return None
    return nested_start(families[name], results[lobe])


def _nested_floor(results: dict, families: dict) -> dict:
    """``results`` with every two-component family at least as good as its nested lobe.

    A two-component family holds its forward lobe alone at ``w = 1`` (``Family.nested_lobe``), so
    its maximum log-likelihood is at least the lobe's. When its own search ended lower (a global
    stage lost on noisy renders, a local stage the race skipped), its best known point is the
    lobe's optimum: reported there, with the lobe's verified log-likelihood and error, its status
    saying so (``"nested_floor"``). Its BIC is then the lobe's plus its extra parameters' penalty,
    so it is never chosen over the lobe (:func:`_chosen`). Measured on the 256 x 256 soap benchmark
    truth (``hg:0.5``) before this floor and the nested start of the global stage: ``hg+hg`` ended at
    log L -102,800 and ``vmf+iso`` at -3,640,000 while ``hg`` and ``vmf`` reached -54,900 and
    -62,600: dBIC 95,800 and 7,170,000 reported for families that contain the winner.
    """
    out = dict(results)
    for name, own in results.items():
        lobe = families[name].nested_lobe
        if lobe is None or lobe not in results or not math.isfinite(results[lobe].log_likelihood):
            continue
        collapsed = own.status.get("local", {}).get("collapsed", False)
        if not collapsed and results[lobe].log_likelihood <= own.log_likelihood:
            continue
        at = results[lobe]
        fam = families[name]
        values = _nested_start(families, results, name)
        own_log_likelihood = own.log_likelihood if math.isfinite(own.log_likelihood) else None  # JSON: no inf
        status = {**own.status, **{k: at.status[k] for k in VERIFICATION_KEYS if k in at.status},
                  "nested_floor": {"lobe": lobe, "own_log_likelihood": own_log_likelihood, "own_phase": own.phase}}
        out[name] = replace(at, family=name, parameters={n: float(v) for n, v in zip(fam.names, values)},
                            phase=fam.phase(values).to_spec(), nfev=own.nfev, seconds=own.seconds,
                            success=own.success, status=status)
    return out


def _polish_contenders(measurement, families, results, entries, settings, n_pixels, progress) -> list[dict]:
    """Polish the winner, then any rival its polish could have beaten unfairly; the new ranking.

    The polish (``fitting.optimise``, stage 3) moves a fit from an optimum of noisy renders to
    the data's, and its log-likelihood gains by as much as that noise had cost. A rival left
    unpolished carries the same handicap, maybe a larger one: while it trails the polished winner
    by less than ``RACE_GAIN_FACTOR`` x the largest gain seen (in BIC, as the race allows for local
    gains) plus twice the difference's Monte Carlo error, it is polished too. The gains are the
    polishes' and the race's local stages' (``status["local"]["gain"]``, :func:`_race`): a winner
    whose polish is not kept gained nothing (``fitting.optimise._kept_polish``), yet a rival's local
    stage may have stopped far short of its family's best. Measured on the ``wax_hg`` sample (truth
    ``hg:0.9``): the race put ``vmf+vmf`` first and left ``hg`` at ``hg:0.865``, 77,800 behind in BIC;
    owed a polish by ``vmf+vmf``'s polish gain alone (398 in log L), ``hg`` was not polished and
    ``vmf+vmf`` won (the wrong kind, D_C 0.192 off); owed one by the local gains, ``hg`` gained 42,300
    and won (``hg:0.8999``, D_C 0.0014 off). On the 256 x 256 soap benchmark truth (``hg:0.5``)
    the winner's polish alone handed the win to ``hg+iso`` (0.94 hg:0.528 + 0.06 iso) over an
    unpolished ``hg`` whose local optimum was 1,400 in log L below the truth's.

    Only a rival whose forward lobe is of the other kind than the winner's (HG or vMF: the
    shape-class question: teardrop or apple, Sec. 3.2 and Fig. 3) is polished: the kind's most
    general family first (the most parameters: it holds the kind's smaller ones, a lobe at ``w = 1``,
    an isotropic share as a backward HG lobe at ``g_b = 0``), the best by its BIC's upper bound
    among equals (plus twice its error: a lucky noisy verification does not choose it), then,
    while none of the polished ones leads, the next, ``POLISH_RIVALS_PER_KIND`` at most (1: its
    measurements). Ranked by their unpolished optima, a smaller family's lead is its local stage's
    luck: on the two-lobe ``wax_mix`` sample (truth ``0.9*vmf:25+0.1*hg:-0.3``, log L -24,600 at
    7.68M photons) the race left ``vmf+iso`` at -32,772 and ``vmf+hg`` at -35,852 +- 323; polished,
    ``vmf+iso`` reached -31,579 and ``vmf+hg`` -26,928 +- 203 (D_C 0.029 off), ahead of the polished
    winner ``hg+hg`` (-28,598 +- 243, D_C 0.061 off), which no rival had been owed a polish against
    (its own polish was not kept). When a rival's polish puts its kind first, the other kind's
    rivals are polished in turn (the same cap). A rival reported at its nested lobe's optimum
    (:func:`_nested_floor`: its own fit ended below its lobe's) has that optimum as its best known
    point, and its lobe is polished in its place (the kind's one polish): measured on the 256 x 256
    soap benchmark truth (``hg:0.5``) with ``FitSettings.seed`` 3, ``vmf+vmf`` led the race and was
    polished (-55,106 +- 56 at 7.68M photons); the HG kind's rival ``hg+vmf``, polished from its own
    local optimum (24 s, 3,891 gained), stayed below ``hg``'s unpolished ``hg:0.4955`` (-55,178 +- 70),
    and the wrong kind won, ``hg`` indistinguishable. Families of one kind
    differ by a second component (an isotropic or backward share), and their ranking at the
    polish's precision is the render noise's: polished, the one with an extra component fits that
    noise and wins by it (measured on that truth after the direction MIS, ``renderer.slab_tracer``:
    ``hg+vmf``, 0.96 ``hg:0.519`` + 0.04 of a backward vMF, polished beat the polished ``hg`` by 33
    in log L with standard errors of 120; ``hg+iso`` and ``hg+vmf`` both polished as rivals of
    ``hg``, all families took 271 s), while a second component the data need beats the single lobe
    unpolished, by far more than a polish gains. A same-kind rival stays ranked at its local optimum
    and is reported as indistinguishable when it is; its C-bar and D_C are the winner's kind's.

    Families polished before (``status["polish_gain"]``, the log-likelihood their polish gained,
    0 when their renders were quiet enough) are not polished again; their gains count. The winner
    is always polished, of a polished kind or not (a refined ranking may put an unpolished one first).
    The first polished is the winner or a simpler family of the other kind the data cannot tell
    from it (:func:`_first_polished`).
    """
    polished = {name for name, r in results.items() if "polish_gain" in r.status}
    # both are finite: _race records no non-finite local gain, and polish gains are made finite below
    gain = max([results[name].status["polish_gain"] for name in polished]
               + [r.status.get("local", {}).get("gain", 0.0) for r in results.values()], default=0.0)
    for _ in range(len(entries)):
        winner = _chosen(entries, families)
        if not polished:
            winner = _first_polished(entries, families, winner)
        kind = families[winner["family"]].has_vmf_forward_lobe
        rivals_polished = sum(families[name].has_vmf_forward_lobe != kind for name in polished)
        contenders = [e for e in entries if e["family"] not in polished
                      and not e.get("status", {}).get("local", {}).get("skipped")
                      and (e is winner or (families[e["family"]].has_vmf_forward_lobe != kind
                                           and rivals_polished < POLISH_RIVALS_PER_KIND))]
        if not contenders:
            break
        # of the other kind's, the most general family (it holds the kind's smaller ones), the best by
        # its BIC's upper bound (+2 se) among equals: a noisy verification's luck does not choose it
        rival = winner if winner in contenders else min(
            contenders, key=lambda e: (-families[e["family"]].dimension, _bic_upper_bound(e)))
        if rival is not winner and (gain <= 0.0 or rival["bic"] - winner["bic"] > (
                RACE_GAIN_FACTOR * 2.0 * gain + 2.0 * rival["delta_bic_stderr"])):
            break  # no gain: nothing unfair to make up for (a close call is refined instead)
        name = rival["family"]
        lobe = rival.get("status", {}).get("nested_floor", {}).get("lobe")
        if rival is not winner and lobe is not None and lobe not in polished:
            name = lobe  # the rival's best known point is its nested lobe's optimum: that is polished
        before = results[name].log_likelihood

        def polish_progress(info, name=name):
            if progress is not None:
                progress({"family": name, **info})

        if rival is winner or screened(results[name].status):
            fit = polish_fit(measurement, families[name], results[name], settings, progress=polish_progress)
        else:
            fit = _scouted_polish(measurement, families[name], results[name], winner, settings, n_pixels,
                                  polish_progress)
        gained = fit.log_likelihood - before
        gained = gained if math.isfinite(gained) else 0.0  # a start or end with no likelihood (-inf)
        results[name] = replace(fit, status={**fit.status, "polish_gain": gained})
        polished.add(name)
        gain = max(gain, gained)
        entries = _ranked(results, families, n_pixels)
    return entries


def _first_polished(entries: list[dict], families: dict, winner: dict) -> dict:
    """The family polished first (:func:`_polish_contenders`): the simplest of the winner and the
    families of the other forward kind with fewer parameters that the data cannot tell from the
    leader (:func:`_too_close`).

    Which of such a pair leads before the polishes is the local stages' render noise, and the
    first polished is polished in full where the other, its rival, scouts first
    (:func:`_scouted_polish`): the simpler goes first, so that a complex mimic that answers alike
    it (:func:`_alike`) is scouted rather than polished in full. Measured on the 256 x 256 soap
    benchmark truth (``hg:0.5``, seed 1, session 25): ``vmf+vmf`` led the race, 968 in BIC ahead of
    ``hg`` (the difference's error ~1,000), was polished in full first (28 s: 18 renders at 510k
    photons, 4 parameters) and lost 70 in log L; ``hg``'s polish then gained 700 and won. Either
    way round, the one behind after the first polish is polished as a rival, in full unless its
    scout leaves it beyond reach or alike the winner with no gain told from the noise; one still
    ahead is the winner and polished in full.
    """
    close = set(_too_close(entries))
    kind, dimension = families[winner["family"]].has_vmf_forward_lobe, families[winner["family"]].dimension
    simpler = [e for e in entries if e["family"] in close and families[e["family"]].has_vmf_forward_lobe != kind
               and families[e["family"]].dimension < dimension]
    return min([winner, *simpler], key=lambda e: (families[e["family"]].dimension, e["bic"]))


def _scouted_polish(measurement, fam, result, winner: dict, settings, n_pixels: int, progress):
    """A rival's polish (:func:`_polish_contenders`): a scout first, the full polish if it comes within reach.

    The scout polishes with ``RIVAL_SCOUT_SHARE`` x ``POLISH_TARGET_SHARE`` of render noise (about
    1 / ``RIVAL_SCOUT_SHARE`` of the polish's photons, still many times the local stage's). A rival
    still trailing the polished winner by more than ``RACE_GAIN_FACTOR`` x 2 x the scout's gain (in
    BIC, as the rivals' gate) plus twice the difference's Monte Carlo error is beyond the full
    polish's reach, which from the scout's end gains what the last factor of render noise costs;
    it is reported at the scout's verified optimum, ``status["polish"]["scout"]`` saying so. Within
    reach, the full polish continues from the scout's end. Measured on the 256 x 256 soap benchmark
    truth (``hg:0.5``, session 20): the rival ``vmf+vmf``'s full polish (14 renders at 544k
    photons, 24 s) gained 114 in log L and left it 737 behind the polished ``hg``.

    Nor is a scout polished in full that answers alike the winner (:func:`_alike`) and gained no
    more than twice its gain's Monte Carlo error: a scout that found no gain it could tell from the
    noise leaves the full polish little to find (the reach above allows it twice the scout's gain),
    and a rival alike the winner within the noise is not refined either
    (:func:`_undecided`): its polish could change which of two phase functions of one appearance is
    named, not the appearance. Measured on that truth (session 25, seed 3): ``vmf+vmf``'s scout and
    full polish gained 66 in log L together (errors 373 and 560 at 480k photons), ending C-bar 0.0045
    and D_C 0.008 from the polished ``hg``, teardrops both; the full polish took ~30 s of 117 s (the
    scout alone 8 s).
    A rival the data favour gains far more: ``wax_mix``'s ``vmf+hg`` gained 8,900
    (:func:`_polish_contenders`).
    """
    before = result.log_likelihood
    model = ForwardModel(measurement, fam)  # one model: the full polish reuses the scout's probe render
    scout = polish_fit(measurement, fam, result, settings, progress=progress,
                       target_share=RIVAL_SCOUT_SHARE * POLISH_TARGET_SHARE, model=model)
    if "polish" not in scout.status:  # quiet enough for the scout: the full polish decides
        return polish_fit(measurement, fam, result, settings, progress=progress, model=model)
    gained = scout.log_likelihood - before
    gained = gained if math.isfinite(gained) else 0.0
    behind_bic = _bic(scout.log_likelihood, fam, n_pixels) - winner["bic"]
    reach = RACE_GAIN_FACTOR * 2.0 * max(gained, 0.0) + 2.0 * _delta_bic_stderr(
        scout.log_likelihood_stderr, winner["log_likelihood_stderr"])
    noise = 2.0 * math.hypot(scout.log_likelihood_stderr, result.log_likelihood_stderr)
    why = None
    if behind_bic > reach:
        why = f"{behind_bic:.0f} behind the winner in BIC, beyond the full polish's reach ({reach:.0f})"
    elif behind_bic > 0.0 and gained <= noise and _alike(asdict(scout), winner):
        why = (f"answers alike the winner {winner['family']} and gained {gained:.0f} in log L, within twice "
               f"the gain's Monte Carlo error ({noise:.0f}): not worth a full polish")
    if why is not None:
        record = {**scout.status["polish"], "scout": True, "message": f"{scout.status['polish'].get('message', '')}; "
                  f"scout at {RIVAL_SCOUT_SHARE:g}x the target render noise: {why}"}
        return replace(scout, status={**scout.status, "polish": record})
    full = polish_fit(measurement, fam, scout, settings, progress=progress, model=model)
    return replace(full, status={**full.status, "polish": {**full.status.get("polish", {}), "scouted": True}})


def _chosen(entries: list[dict], families: dict) -> dict:
    """The winner: the BIC leader, or the simplest family of its forward kind the data cannot tell from it.

    Among families the data cannot tell apart (:func:`_too_close`), the one with the fewest
    parameters [Hastie2009]_ (sec. 7.10, the one-standard-error rule), within the leader's forward-lobe
    kind (the shape class stays the leader's). A single lobe is a two-component family at weight 1
    (``renderer.phase.families``), so a larger family's maximum likelihood is at least the lobe's:
    ahead of it by less than the noise, it wins by how well its local search happened to
    converge on noisy renders, not by what the data say. Measured on the 256 x 256 soap benchmark
    truth (``hg:0.5``): unpolished, ``hg``, ``hg+iso`` and ``hg+vmf`` led in turn over runs with the
    same data, each then polished as the winner (13-27 s each) and the others refined.

    A simpler family that trails a family of the other kind (by the point estimates) is not
    chosen: the one-standard-error rule picks among answers to one question, and if the leader's
    kind is the answer, a family behind the other kind's best is not one. Measured on ``wax_mix``
    (``tests/test_model_selection.py``): ``hg+iso``, 4,000 in log L behind ``vmf+hg`` by its own
    estimate, won as the simplest within the noise of a noisy ``hg+hg``.

    Across the kinds, a close family that answers alike (:func:`_alike`: C-bar and D_C within
    ``ALIKE_MEAN_COSINE`` and ``ALIKE_D_C``, one shape class) and has fewer parameters is chosen
    over that choice: the kind's question has one answer there, and the one-standard-error rule
    applies as within a kind (Fig. 1a: different phase functions, one appearance).

    .. [Hastie2009] T. Hastie, R. Tibshirani and J. Friedman, *The Elements of Statistical
       Learning*, 2nd ed., Springer, 2009.
    """
    leader = entries[0]
    close = set(_too_close(entries))
    kind = families[leader["family"]].has_vmf_forward_lobe
    # a simpler family that trails a family of the other kind is no answer for the leader's kind
    bar = min((e["bic"] for e in entries if families[e["family"]].has_vmf_forward_lobe != kind), default=math.inf)
    same = [e for e in entries if e is leader or (e["family"] in close and e["bic"] <= bar
                                                  and families[e["family"]].has_vmf_forward_lobe == kind)]
    choice = min(same, key=lambda e: (families[e["family"]].dimension, e["bic"]))
    # a close family of the other kind that answers alike (:func:`_alike`): the kind is no question
    alike = [e for e in entries if e["family"] in close and families[e["family"]].has_vmf_forward_lobe != kind
             and _alike(e, choice)]
    return min([choice, *alike], key=lambda e: (families[e["family"]].dimension, e["bic"]))


def _undecided(entries: list[dict], families: dict) -> list[str]:
    """The close calls (:func:`_too_close`) whose refinement could change the winner (:func:`_chosen`).

    A family of the winner's forward kind with more parameters that trails it can, refined, only
    be told apart from it as the worse (or, rarely, jump ahead of it by twice the error); it is
    reported as indistinguishable unrefined, the conservative answer, and its 64x render (3.6 s on
    the 256 x 256 soap benchmark truth, where ``hg+vmf`` trailed the polished ``hg`` within the
    noise) is saved. A close family of the other kind that answers alike (:func:`_alike`) is not
    refined either: refined, it could only change which of two phase functions of one appearance
    and one shape class is named (the winner is the simpler, :func:`_chosen`, and the other is
    reported as indistinguishable, ``FitReport.alike``). Other close families of the other kind,
    with fewer or as many parameters, or ahead of the winner (the leader when the winner is a
    simpler family) are refined.
    """
    winner = _chosen(entries, families)
    kind, dimension = families[winner["family"]].has_vmf_forward_lobe, families[winner["family"]].dimension
    undecided = []
    for e in _indistinguishable(entries, winner):
        fam = families[e["family"]]
        if fam.has_vmf_forward_lobe == kind and fam.dimension > dimension and e["bic"] >= winner["bic"]:
            continue
        if fam.has_vmf_forward_lobe != kind and _alike(e, winner):
            continue
        undecided.append(e["family"])
    return undecided


def _alike(entry: dict, other: dict) -> bool:
    """Whether two fits answer alike: C-bar within ``ALIKE_MEAN_COSINE``, D_C within ``ALIKE_D_C``,
    and their verification renders' glows of one shape class (``status["predicted_shape"]``; a fit
    without one is not alike any)."""
    shapes = [e.get("status", {}).get("predicted_shape", {}).get("shape_class") for e in (entry, other)]
    return (shapes[0] is not None and shapes[0] == shapes[1]
            and abs(entry["mean_cosine"] - other["mean_cosine"]) <= ALIKE_MEAN_COSINE
            and abs(entry["D_C"] - other["D_C"]) <= ALIKE_D_C)


def _to_refine(entries: list[dict], families: dict, close: list[str], results: dict, cap: int) -> list[str]:
    """The families to verify again with 4x the photons: of each close call, the member(s) worth it.

    Each close call is a pair, the winner (:func:`_chosen`) and a close family or the BIC leader,
    each stood for by the family whose render scores it (:func:`_scored_by`: a family reported at
    its nested lobe's optimum is scored by the lobe's verification, and re-verifying its own,
    lower fit cannot change the call); a pair scored by one render is no call of noise. A
    render's variance falls at least as 1 / photons (faster where the render's noise dominates
    the residuals), so a 4x verification of a member halves its error ``se`` at least. The pair
    is told apart when its BIC difference exceeds ``DISTINGUISHABLE_BIC`` + 2 x 2 x the two
    errors in quadrature (:func:`_too_close`); of the members below the verification's cap
    (``fitting.optimise.VERIFY_MAX_PHOTONS_FACTOR``), the refinement with the fewest photons
    (4x each refined member's) whose halved errors would tell the pair apart at its present
    difference is chosen. When none would (a difference within the noise of any), the member
    that removes the most of the difference's variance per photon (se^2 / N: 3/4 of its se^2 for
    4 N photons) is refined, and the other with it unless it removes less than
    ``REFINE_WORTH_SHARE`` of that.

    Measured on the 256 x 256 soap benchmark truth (``hg:0.5``, one run's race state replayed):
    with every close member refined by its own render and both members of a call refined
    together, the close call ``hg`` / ``vmf+vmf`` took 25M photons of refinement (73 s): after
    ``vmf+vmf`` led at 1.92M photons, ``hg``'s three floored families were re-verified at 1.92M
    beside ``hg`` itself (15 s for nothing), and both members went to 7.68M, where the rival's
    render alone (se 177 to 69) told them apart (``hg``'s se 143 to 37: 20 s that changed nothing).
    """
    winner = _scored_by(_chosen(entries, families))
    by_name = {e["family"]: e for e in entries}
    chosen = []
    pairs = dict.fromkeys(_scored_by(by_name[name]) for name in [entries[0]["family"], *close])
    for other in pairs:
        if other == winner:
            continue
        se = {name: by_name[name]["log_likelihood_stderr"] for name in (winner, other)}
        photons = {name: results[name].status.get("verification_photons", 0) for name in (winner, other)}
        eligible = [name for name in (winner, other) if 0 < photons[name] < cap]
        difference = abs(by_name[other]["bic"] - by_name[winner]["bic"])
        options = [[name] for name in eligible] + ([eligible] if len(eligible) == 2 else [])
        resolving = [option for option in options if not _within_noise(difference, _delta_bic_stderr(
            *(se[n] / (2.0 if n in option else 1.0) for n in (winner, other))))]
        if resolving:
            chosen += min(resolving, key=lambda option: sum(photons[n] for n in option))
            continue
        worth = {name: se[name] ** 2 / photons[name] for name in eligible}
        best = max(worth.values(), default=0.0)
        chosen += [name for name, w in worth.items() if w >= REFINE_WORTH_SHARE * best]
    return list(dict.fromkeys(chosen))


def _indistinguishable(entries: list[dict], winner: dict) -> list[dict]:
    """The entries the data cannot tell from the winner: the BIC leader's close calls and the leader."""
    close = set(_too_close(entries))
    return [e for e in entries if e is not winner and (e is entries[0] or e["family"] in close)]


def fitted_entry(measurement: Measurement, entry: dict) -> dict:
    """The entry point as the fit places it, in photo pixels: ``entry_px``, ``entry_source``, ``entry_shift_px``.

    A measured entry point (``acquisition.registration``) moves within its uncertainty with the
    fit (``fitting.entry_point``): the render that matches the glow best also says where the
    laser entered, from the whole glow rather than the edge alone. On the bundled samples, with
    the sidecar's entry point removed, the registration's errors of 0.74 (soap vMF) and 0.23 px
    (soap HG) became 0.02 and 0.04 px at the truth's phase function. A given entry point is kept.
    """
    reg = measurement.registration
    shift = entry.get("status", {}).get("entry_shift")
    dx, dy = (0.0, 0.0) if shift is None else (float(shift[0]), float(shift[1]))
    scale, offset = measurement.grid_scale, measurement.grid_offset
    x, y = (reg.entry_px[0] + dx) * scale + offset, (reg.entry_px[1] + dy) * scale + offset
    return {"entry_px": [float(x), float(y)],
            "entry_source": "fit" if shift is not None else reg.source,
            "entry_shift_px": [float(dx * scale), float(dy * scale)]}


def _race(measurement, families: dict, starts: dict, settings, stage_progress, refined: dict | None = None) -> dict:
    """Local stages in order of the global optima's verified log-likelihood, skipping the hopeless.

    ``refined``: families whose local stage has run already (a lobe that a mixture starts from,
    ``fitting.optimise.refine_nested_lobe``), which are not run again nor skipped.

    A family is not refined when, after ``RACE_MIN_REFINED`` others were, its verified global
    optimum trails the best refined family by more than ``RACE_GAIN_FACTOR`` x the largest gain
    any refined family made in its local stage, plus four standard errors of the difference: its
    own local stage could not close that gap unless it gained far more than any other did. It is
    reported at its global optimum (a lower bound of its maximum log-likelihood), its status
    saying why. A refined family's ``status["local"]["gain"]`` is what its local stage gained in log L
    over its verified global optimum (:func:`_polish_contenders` allows for it too); a family whose
    local stage searched nothing (``status["local"]["searched"]`` False) records none.
    """
    order = sorted(starts, key=lambda name: -starts[name].log_likelihood)
    results, gains, refined = {}, [], refined or {}
    for name in order:
        start = starts[name]
        fam = families[name]
        why = None if name in refined else _collapsed(fam, start, starts.get(fam.nested_lobe))
        if why is not None:
            message = f"skipped: {why}; reported at {fam.nested_lobe}'s optimum"
            results[name] = replace(start, status={**start.status, "local": {
                "code": 0, "message": message, "photons": 0, "skipped": True, "collapsed": True}})
            continue
        if len(gains) >= RACE_MIN_REFINED and name not in refined:
            leader = max(results.values(), key=lambda r: r.log_likelihood)
            allowance = RACE_GAIN_FACTOR * max(max(gains), 0.0)
            gap = leader.log_likelihood - start.log_likelihood
            if allowance + 4.0 * math.hypot(leader.log_likelihood_stderr, 0.5 * start.log_likelihood_stderr) \
                    < gap <= allowance + 4.0 * math.hypot(leader.log_likelihood_stderr, start.log_likelihood_stderr):
                # only the verification's noise keeps it in: verify again with 4x the photons
                start = refine_verification(measurement, families[name], start)
                gap = leader.log_likelihood - start.log_likelihood
            margin = allowance + 4.0 * math.hypot(leader.log_likelihood_stderr, start.log_likelihood_stderr)
            if gap > margin:
                message = (f"skipped: the global optimum trails {leader.family} by {gap:.0f} in log L, more "
                           f"than {RACE_GAIN_FACTOR:g} x the largest local gain ({max(gains):.0f}) + 4 se")
                results[name] = replace(start, status={**start.status, "local": {
                    "code": 0, "message": message, "photons": 0, "skipped": True}})
                continue
        fit = refined.get(name) or continue_fit(measurement, families[name], start, settings,
                                                progress=stage_progress(name), polish=False, quiet=False)
        if _could_lead(fit, results.values()):
            fit = quieter_verification(ForwardModel(measurement, fam), fit, settings or FitSettings())
        gain = fit.log_likelihood - start.log_likelihood
        if not math.isfinite(gain) or not fit.status.get("local", {}).get("searched", True):
            # a verification with no likelihood (-inf), or no local search (a screen about C-bar,
            # fitting.optimise): no gain to allow for, only two verifications' noise (+-1,100 in log L
            # on the soap benchmark truth, which made more rivals look owed a polish)
            results[name] = fit
            continue
        gains.append(gain)
        results[name] = replace(fit, status={**fit.status, "local": {**fit.status.get("local", {}), "gain": gain}})
    return {name: results[name] for name in starts}


def _collapsed(fam: Family, start: FitResult, lobe: FitResult | None) -> str | None:
    """Why the two-component ``fam``'s global optimum ``start`` found no mixture better than its
    nested lobe's global optimum ``lobe`` (:func:`_race`), or None when it did (or has no lobe).

    Its second share is at most ``COLLAPSED_SHARE`` (the optimum is the lobe alone), or its verified
    log-likelihood is no higher than the lobe's (both verifications have the same photons and seed,
    ``fitting.optimise.GLOBAL_VERIFY_PHOTONS_FACTOR``): the search, which started at the lobe's
    optimum (``Family.values_at_nested``), ended on a point that its own renders' noise favoured, not
    the data. Such an end is mostly a sharp lobe on its bound, whose spiky renders score high on
    one seed (the render-noise subtraction of ``fitting.likelihood.raw_log_likelihood`` is unbiased,
    not small): measured on the 256 x 256 soap benchmark truth (``hg:0.5``, seed 1) ``hg+hg`` at 0.60
    ``hg:0.93`` + 0.40 ``hg:-0.39``, ``vmf+hg`` and ``vmf+vmf`` at kappa 150, 410,000 / 3,080,000 / 38,000
    in log L below their lobes' verifications (13 / 17 / 1.9 standard errors; the lobes' global stages
    by a 20-render CRS2); the race refined such
    ends from there (30-36 renders at 60k photons, ~9 s each) to below their lobes. The families whose
    search found a mixture were far above (seed 3: ``vmf+hg``, ``vmf+vmf`` and ``vmf+iso`` 230,000-287,000,
    24-41 standard errors, over a poor ``vmf`` optimum, kappa 1.13 from a 20-render CRS2; on the
    ``wax_mix`` sample, truth ``0.9*vmf:25+0.1*hg:-0.3``, all six screened ones 2.8-10 standard errors
    above their lobes).
    """
    if lobe is None:
        return None
    share = fam.second_share([start.parameters[n] for n in fam.names])
    if share <= COLLAPSED_SHARE:
        return f"its global optimum is its nested lobe alone (second share {share:.1e})"
    if math.isfinite(lobe.log_likelihood) and not start.log_likelihood > lobe.log_likelihood:
        return (f"its verified global optimum scores no higher than its nested lobe's ({start.log_likelihood:.0f} "
                f"against {lobe.log_likelihood:.0f} in log L): its search found no mixture better")
    return None


def _could_lead(result: FitResult, others) -> bool:
    """Whether ``result``'s verified log-likelihood is within ``RACE_QUIET_STDERRS`` standard errors
    of the difference (in quadrature) of the best of ``others``, or none of them has one (:func:`_race`)."""
    scored = [r for r in others if math.isfinite(r.log_likelihood)]
    if not scored or not math.isfinite(result.log_likelihood):
        return True
    leader = max(scored, key=lambda r: r.log_likelihood)
    return leader.log_likelihood - result.log_likelihood <= RACE_QUIET_STDERRS * math.hypot(
        leader.log_likelihood_stderr, result.log_likelihood_stderr)


def _ranked(results: dict, families: dict, n_pixels: int) -> list[dict]:
    """Entries of :class:`FitReport.families`, best BIC first, with their differences to it."""
    entries = []
    for name, result in _nested_floor(results, families).items():
        fam = families[name]
        bic = _bic(result.log_likelihood, fam, n_pixels)
        entry = asdict(result)
        entry.update(bic=bic, evidence=-0.5 * bic, has_vmf_forward_lobe=fam.has_vmf_forward_lobe)
        entries.append(entry)
    entries.sort(key=lambda e: e["bic"])
    for e in entries:
        e["delta_bic"] = e["bic"] - entries[0]["bic"]
        # two entries scored by one render (a family at its nested lobe's optimum) differ by no noise
        same = _scored_by(e) == _scored_by(entries[0])
        e["delta_bic_stderr"] = 0.0 if same else _delta_bic_stderr(e["log_likelihood_stderr"],
                                                                   entries[0]["log_likelihood_stderr"])
    return entries


def _bic(log_likelihood: float, fam: Family, n_pixels: int) -> float:
    """BIC of a fit of ``fam`` over ``n_pixels``: -2 log L + k log n, k its parameters and the scale."""
    return -2.0 * log_likelihood + (fam.dimension + 1) * math.log(max(n_pixels, 2))


def _bic_upper_bound(entry: dict) -> float:
    """``entry``'s BIC plus twice its Monte Carlo error (2 x 2 ``log_likelihood_stderr``)."""
    return entry["bic"] + 4.0 * entry["log_likelihood_stderr"]


def _scored_by(entry: dict) -> str:
    """The family whose verification render gave ``entry``'s log-likelihood (:func:`_nested_floor`)."""
    return entry.get("status", {}).get("nested_floor", {}).get("lobe", entry["family"])


def _too_close(entries: list[dict]) -> list[str]:
    """Families the data cannot tell from the winner: dBIC < 10 + 2 x its Monte Carlo error."""
    return [e["family"] for e in entries[1:] if _within_noise(e["delta_bic"], e["delta_bic_stderr"])]


def _delta_bic_stderr(stderr_a: float, stderr_b: float) -> float:
    """Monte Carlo error of a BIC difference: 2 x the two log-likelihood errors in quadrature."""
    return 2.0 * math.hypot(stderr_a, stderr_b)


def _within_noise(delta_bic: float, delta_bic_stderr: float) -> bool:
    """Whether a BIC difference is too small to tell two families apart: under 10 + 2 x its error."""
    return delta_bic < DISTINGUISHABLE_BIC + 2.0 * delta_bic_stderr
