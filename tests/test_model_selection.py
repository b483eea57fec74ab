"""Model selection across families: BIC ranking, verification photons where the ranking needs them."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

import fitting.model_selection as selection
import fitting.optimise as optimise
from acquisition.load import load_measurement
from fitting.model_selection import DISTINGUISHABLE_BIC, FitReport, fit_families
from fitting.optimise import FitResult, FitSettings
from renderer.phase import parse_phase
from renderer.phase.families import family

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
from tests.slow_size import FULL


def _fake_result(name: str, log_likelihood: float, stderr: float, values=None) -> FitResult:
    fam = family(name)
    values = fam.centre() if values is None else values
    return FitResult(family=name, parameters=dict(zip(fam.names, map(float, values))),
                     phase=fam.phase(values).to_spec(), mean_cosine=0.0, D_C=0.0, C2=0.0,
                     log_likelihood=log_likelihood, chi2_per_pixel=1.0, scale=1.0, nfev=1, success=True,
                     status={"verification_photons": 1000, "verification_seed": 1}, seconds=0.0,
                     log_likelihood_stderr=stderr)


def _scouted(result):
    """A stand-in polish's result as a rival's scout returns it (``status["polish"]`` set)."""
    return replace(result, status={**result.status, "polish": {"method": "bobyqa"}})


def _run_race(monkeypatch, names, global_fit, continue_fit, refine_verification=None) -> FitReport:
    """fit_families over ``names`` with the race's stages replaced by stand-ins (no polish)."""
    monkeypatch.setattr(selection, "global_fit", global_fit)
    monkeypatch.setattr(selection, "continue_fit", continue_fit)
    monkeypatch.setattr(selection, "polish_fit", lambda measurement, fam, result, settings=None, progress=None, target_share=None, model=None: result)
    monkeypatch.setattr(selection, "refine_verification",
                        refine_verification or (lambda measurement, fam, result, factor=4: result))
    return fit_families(load_measurement(SAMPLES / "soap_hg.dng"), list(names))


def _race_and_polishes(monkeypatch, table: dict) -> tuple[FitReport, list[str]]:
    """fit_families over ``table``'s families (name: global optimum's log L, local optimum's, their
    error, polished log L), every stage a stand-in: (the report, the families fully polished in order)."""
    polished = []

    def polish_fit(measurement, fam, result, settings=None, progress=None, target_share=None, model=None):
        if target_share is not None:  # a rival's scout (_scouted_polish): as far as the stand-in polish
            return _scouted(replace(result, log_likelihood=table[fam.name][3]))
        polished.append(fam.name)
        return replace(result, log_likelihood=table[fam.name][3])

    monkeypatch.setattr(selection, "global_fit", lambda measurement, fam, settings=None, progress=None, start=None:
                        _fake_result(fam.name, table[fam.name][0], table[fam.name][2]))
    monkeypatch.setattr(selection, "continue_fit", lambda measurement, fam, result, settings=None,
                        progress=None, polish=True, quiet=True: replace(result, log_likelihood=table[fam.name][1]))
    monkeypatch.setattr(selection, "polish_fit", polish_fit)
    monkeypatch.setattr(selection, "refine_verification", lambda measurement, fam, result, factor=4: result)
    return fit_families(load_measurement(SAMPLES / "soap_hg.dng"), list(table)), polished


@pytest.fixture
def stand_in_fits(monkeypatch):
    """fit_family and refine_verification replaced: log-likelihoods from a table; refining
    moves a family to its `refined` value with a quarter of the error."""
    table = {"hg": (-1000.0, 5.0, -1000.0), "vmf": (-1010.0, 5.0, -1030.0), "hg+iso": (-5000.0, 5.0, None),
             "vmf+iso": (-5000.0, 5.0, None)}
    refined, polished = [], []

    def fit_family(measurement, fam, settings=None, progress=None, polish=True, start=None):
        assert not polish  # only the winner is polished, after the ranking
        value, stderr, _ = table[fam.name]
        return _fake_result(fam.name, value, stderr)

    def polish_fit(measurement, fam, result, settings=None, progress=None, target_share=None, model=None):
        if target_share is not None:  # a rival's scout (_scouted_polish): as far as the stand-in polish
            return _scouted(result)
        polished.append(fam.name)
        return result

    def refine_verification(measurement, fam, result, factor=4):
        refined.append(fam.name)
        return replace(result, log_likelihood=table[fam.name][2], log_likelihood_stderr=result.log_likelihood_stderr / 2)

    monkeypatch.setattr(selection, "fit_family", fit_family)
    monkeypatch.setattr(selection, "refine_verification", refine_verification)
    monkeypatch.setattr(selection, "polish_fit", polish_fit)
    return refined, polished


def test_only_the_winner_and_families_too_close_to_call_are_verified_again(stand_in_fits):
    measurement = load_measurement(SAMPLES / "soap_hg.dng")
    report = fit_families(measurement, ["hg", "vmf", "hg+iso"])
    refined, polished = stand_in_fits
    # vmf is 20 BIC behind with an error of 2 * hypot(5, 5) = 14: under 10 + 28, too close
    assert sorted(refined) == ["hg", "vmf"]
    assert polished == ["hg"]
    # after refinement: 60 behind with an error of 2 * hypot(2.5, 2.5) = 7: told apart
    by_name = {e["family"]: e for e in report.families}
    assert by_name["vmf"]["delta_bic"] == pytest.approx(60.0)
    assert by_name["vmf"]["delta_bic_stderr"] == pytest.approx(2 * math.hypot(2.5, 2.5))
    # hg+iso's own fit (-5000) is below hg's, which it holds at w = 1: reported there, its BIC hg's
    # plus one parameter's penalty (log n = 9.1 for the sample's 9,189 pixels) with no noise between
    # the two (one render): under 10, the data cannot tell it from hg
    iso = by_name["hg+iso"]
    assert iso["status"]["nested_floor"]["own_log_likelihood"] == -5000.0
    assert iso["log_likelihood"] == by_name["hg"]["log_likelihood"]
    assert iso["delta_bic"] == pytest.approx(math.log(int(measurement.valid.sum())))
    assert iso["delta_bic_stderr"] == 0.0
    assert report.indistinguishable == ["hg+iso"]
    assert report.best["family"] == "hg"
    assert FitReport.from_json(report.to_json()) == report


def test_a_clear_winner_costs_no_second_verification(stand_in_fits):
    measurement = load_measurement(SAMPLES / "soap_hg.dng")
    report = fit_families(measurement, ["hg", "vmf+iso"])  # vmf+iso's nested lobe is not fitted
    refined, polished = stand_in_fits
    assert refined == [] and polished == ["hg"]
    assert report.families[1]["delta_bic"] > DISTINGUISHABLE_BIC + 2 * report.families[1]["delta_bic_stderr"]


def test_a_forward_vmf_lobe_wins_on_an_apple_shaped_wax_glow():
    # wax_vmf: truth vmf:10 in wax (samples/make_samples.py), whose glow is an apple (Fig. 3).
    # Measured at these budgets, seeds 1 and 2: hg trails by dBIC 6.2e5 and 6.3e5 with Monte
    # Carlo errors of 6.6e3 and 6.0e3 (a wax glow is sharp: HG cannot make the apple)
    measurement = load_measurement(SAMPLES / "wax_vmf.dng")
    report = fit_families(measurement, ["hg", "vmf"], settings=FitSettings(photons=8_000, global_evaluations=12,
                                                                           local_evaluations=12))
    assert report.best["family"] == "vmf"
    assert report.indistinguishable == []
    assert report.predicted_shape_class == "apple"
    # and the winner meets issue 5's accuracy on this wax sample (the reduced suite's wax accuracy
    # case; test_fit_polish fits it at the default budget under SLABFIT_SLOW=full). Measured in
    # session 20: vmf:10.0013, C-bar 1.3e-5 and D_C 1.4e-4 off (34 s)
    truth = parse_phase(json.loads((SAMPLES / "wax_vmf.truth.json").read_text())["phase"])
    assert abs(report.best["mean_cosine"] - truth.mean_cosine) <= 0.02
    assert abs(report.best["D_C"] - truth.D_C) <= 0.05


def test_the_race_skips_the_local_stage_of_a_family_that_cannot_win(monkeypatch):
    # verified global optima and local-stage results from a table: the three best are refined
    # (gains 100-200); vmf+vmf trails the leader by 400, within 2 x 200 + 4 se, and is refined too;
    # hg trails by 4,100 and is reported at its global optimum, its status saying why (the
    # two-component families' searches all ended above their lobes': none has collapsed onto it)
    table = {"hg+iso": (-1000.0, -900.0), "vmf+iso": (-1100.0, -950.0), "hg+hg": (-1200.0, -1000.0),
             "vmf+vmf": (-1300.0, -1250.0), "hg": (-5000.0, None)}
    refined = []

    def global_fit(measurement, fam, settings=None, progress=None, verify=True, start=None):
        assert verify
        return _fake_result(fam.name, table[fam.name][0], 5.0)

    def continue_fit(measurement, fam, result, settings=None, progress=None, polish=True, quiet=True, start=None):
        assert not polish
        refined.append(fam.name)
        return replace(result, log_likelihood=table[fam.name][1])

    report = _run_race(monkeypatch, table, global_fit, continue_fit)
    assert refined == ["hg+iso", "vmf+iso", "hg+hg", "vmf+vmf"]  # best global optimum first
    by_name = {e["family"]: e for e in report.families}
    assert by_name["hg"]["status"]["local"]["message"].startswith("skipped: the global optimum trails hg+iso by 4100")
    assert report.not_refined == ["hg"]
    assert report.best["family"] == "hg+iso"
    assert by_name["hg"]["log_likelihood"] == -5000.0 and report.at_nested_lobe == {}


def test_the_race_does_not_refine_a_family_whose_search_ended_below_its_nested_lobe(monkeypatch):
    # hg+hg's and vmf+vmf's verified global optima score below hg's and vmf's (a sharp lobe on its
    # bound whose spiky renders scored high on the search's seed): their searches, started at the
    # lobes' optima, found no mixture better, so their local stages would refine the lobes, which
    # the lobes' own do; they are reported at the lobes' refined optima. vmf+iso, above vmf's, is refined
    table = {"hg": (-1000.0, -900.0), "vmf": (-1100.0, -950.0), "vmf+iso": (-1050.0, -940.0),
             "hg+hg": (-1000.5, None), "vmf+vmf": (-40_000.0, None)}
    refined = []

    def global_fit(measurement, fam, settings=None, progress=None, verify=True, start=None):
        return _fake_result(fam.name, table[fam.name][0], 5.0)  # at the box's centre: mixtures (w < 1)

    def continue_fit(measurement, fam, result, settings=None, progress=None, polish=True, quiet=True):
        refined.append(fam.name)
        return replace(result, log_likelihood=table[fam.name][1])

    report = _run_race(monkeypatch, table, global_fit, continue_fit)
    assert refined == ["hg", "vmf+iso", "vmf"]
    by_name = {e["family"]: e for e in report.families}
    for name, lobe in (("hg+hg", "hg"), ("vmf+vmf", "vmf")):
        assert by_name[name]["status"]["local"]["collapsed"]
        assert "scores no higher than its nested lobe's" in by_name[name]["status"]["local"]["message"]
        assert by_name[name]["log_likelihood"] == by_name[lobe]["log_likelihood"]
        assert by_name[name]["parameters"]["w"] == 1.0
    assert report.at_nested_lobe == {"hg+hg": "hg", "vmf+vmf": "vmf"}
    assert report.best["family"] == "hg"


def test_the_race_does_not_refine_a_family_whose_global_optimum_is_its_nested_lobe_alone(monkeypatch):
    # hg+vmf's global search ended at w = 1 (its CRS2 population starts at hg's optimum and found no
    # mixture better): its local stage would refine hg, which hg's own does; it is reported at
    # hg's refined optimum even though its global verification (-990, noise) was above it. hg+iso's
    # and vmf+iso's searches ended on mixtures above their lobes' and are refined
    table = {"hg": (-1000.0, -950.0), "vmf": (-1060.0, -1050.0), "hg+iso": (-998.0, -1000.0),
             "vmf+iso": (-1050.0, -1040.0), "hg+vmf": (-990.0, None)}
    refined, starts = [], {}

    def global_fit(measurement, fam, settings=None, progress=None, verify=True, start=None):
        starts[fam.name] = start
        values = fam.values_at_nested([0.5]) if fam.name == "hg+vmf" else None
        return _fake_result(fam.name, table[fam.name][0], 5.0, values)

    def continue_fit(measurement, fam, result, settings=None, progress=None, polish=True, quiet=True):
        refined.append(fam.name)
        return replace(result, log_likelihood=table[fam.name][1])

    report = _run_race(monkeypatch, table, global_fit, continue_fit)
    assert "hg+vmf" not in refined and sorted(refined) == ["hg", "hg+iso", "vmf", "vmf+iso"]
    # the single lobes' global stages ran first, and each two-component family started at its lobe's optimum
    assert starts["hg"] is None and starts["vmf"] is None
    hg_values = [report.families[0]["parameters"]["g"]]
    assert starts["hg+vmf"] == pytest.approx(family("hg+vmf").values_at_nested(hg_values))
    assert starts["vmf+iso"] == pytest.approx(family("vmf+iso").values_at_nested([family("vmf").centre()[0]]))
    by_name = {e["family"]: e for e in report.families}
    assert by_name["hg+vmf"]["status"]["local"]["collapsed"]
    assert by_name["hg+vmf"]["log_likelihood"] == -950.0
    assert by_name["hg+vmf"]["parameters"]["w"] == 1.0
    assert report.best["family"] == "hg"
    # the CLI and the report name it once, at its lobe's optimum (it is also not refined)
    from slabfit.fit_pipeline import race_notes

    assert "hg+vmf" in report.not_refined and report.at_nested_lobe["hg+vmf"] == "hg"
    assert sum(note.count("hg+vmf") for note in race_notes(report)) == 1


def test_the_race_renders_a_quieter_verification_only_for_families_that_could_lead(monkeypatch):
    # every local stage is verified once; the second, quieter render (its error over the target)
    # goes to the first refined family and to those within RACE_QUIET_STDERRS errors of the
    # difference behind the best so far: vmf, 6,000 behind with errors 1,500 and 300, is ranked
    # behind at either precision and gets none; vmf+iso, 1,000 behind, could lead and gets one
    table = {"hg": (-1000.0, -900.0, 300.0), "vmf+iso": (-1100.0, -1900.0, 900.0),
             "vmf": (-1200.0, -6900.0, 1500.0)}
    quieted, asked = [], []

    def global_fit(measurement, fam, settings=None, progress=None, verify=True, start=None):
        return _fake_result(fam.name, table[fam.name][0], 5.0)

    def continue_fit(measurement, fam, result, settings=None, progress=None, polish=True, quiet=True, start=None):
        asked.append(quiet)
        return replace(result, log_likelihood=table[fam.name][1], log_likelihood_stderr=table[fam.name][2])

    def quieter_verification(model, verified, settings):
        quieted.append(verified.family)
        return replace(verified, log_likelihood_stderr=0.5 * verified.log_likelihood_stderr)

    monkeypatch.setattr(selection, "quieter_verification", quieter_verification)
    monkeypatch.setattr(selection, "RACE_MIN_REFINED", 1)  # the race's path with three families
    report = _run_race(monkeypatch, table, global_fit, continue_fit)
    assert asked == [False, False, False]  # continue_fit's own verification is the first render alone
    assert quieted == ["hg", "vmf+iso"]
    by_name = {e["family"]: e for e in report.families}
    assert by_name["vmf"]["log_likelihood_stderr"] == 1500.0
    assert by_name["hg"]["log_likelihood_stderr"] == 150.0


def test_the_race_verifies_again_a_family_only_its_verification_noise_keeps_in(monkeypatch):
    # hg trails the best refined family (-900) by 3,100 with a verification error of 600 (a bad
    # fit's error is large): beyond 2 x the largest gain (200) + 4 se = 2,800, skipped outright;
    # vmf trails by as much with an error of 700 (margin 3,200), but with half that error it
    # would not be in (1,800): verified again (the stand-in halves its error), then skipped
    table = {"hg+iso": (-1000.0, -900.0), "vmf+iso": (-1100.0, -950.0), "hg+vmf": (-1200.0, -1000.0),
             "hg": (-4000.0, None), "vmf": (-4000.0, None)}
    errors = {"hg": 600.0, "vmf": 700.0}
    refined, verified_again = [], []

    def global_fit(measurement, fam, settings=None, progress=None, verify=True, start=None):
        return _fake_result(fam.name, table[fam.name][0], errors.get(fam.name, 5.0))

    def continue_fit(measurement, fam, result, settings=None, progress=None, polish=True, quiet=True):
        refined.append(fam.name)
        return replace(result, log_likelihood=table[fam.name][1], log_likelihood_stderr=5.0)

    def refine_verification(measurement, fam, result, factor=4):
        verified_again.append(fam.name)
        return replace(result, log_likelihood_stderr=result.log_likelihood_stderr / 2)

    report = _run_race(monkeypatch, table, global_fit, continue_fit, refine_verification)
    assert sorted(refined) == ["hg+iso", "hg+vmf", "vmf+iso"]
    assert verified_again == ["vmf"]
    assert sorted(report.not_refined) == ["hg", "vmf"]


def test_a_winner_whose_renders_stay_noisier_than_the_data_is_flagged(stand_in_fits, monkeypatch):
    # the polish reached its photon cap with the renders still 11x noisier than the data (wax_hg
    # at the default budget): the report says so and what to do; under POLISH_TARGET_SHARE it is quiet
    from fitting.optimise import POLISH_TARGET_SHARE
    from slabfit.fit_pipeline import noisy_best_message

    measurement = load_measurement(SAMPLES / "soap_hg.dng")
    # a polish by response surfaces (after screening) fits a surface through many renders that are
    # meant to be noisier than the data: not flagged
    for share, method, flagged in ((11.0, "bobyqa", True), (0.5 * POLISH_TARGET_SHARE, "bobyqa", False),
                                   (11.0, "response_surface", False)):
        monkeypatch.setattr(selection, "polish_fit", lambda m, fam, result, settings=None, progress=None, target_share=None, model=None, s=share,
                            method=method: replace(result, status=dict(result.status, polish_share=s,
                                                                       polish={"method": method})))
        report = fit_families(measurement, ["hg", "vmf"])
        assert report.best["family"] == "hg"
        assert (report.noisy_best == 11.0) if flagged else (report.noisy_best is None)
    assert "11x noisier than the data" in noisy_best_message(11.0, 30_000)
    assert "--photons 120000" in noisy_best_message(11.0, 30_000)


def test_the_fit_moves_a_measured_entry_point_to_where_the_glow_says(tmp_path):
    # soap_vmf (vmf:2) without the sidecar's entry point: its spot is saturated and its soft edge
    # registers 0.74 photo px ahead of the truth (uncertainty 5 px). The fit profiles the entry
    # shift: at this budget (fitted vmf:1.991) it lands 0.05 px from the truth (soap_hg: 0.23 ->
    # 0.03 px; wax_vmf, registered 6.3 px off: 0.32 px). Bar: issue 4's 0.5 px, and closer than
    # the registration alone.
    import json
    import shutil

    import numpy as np

    shutil.copy(SAMPLES / "soap_vmf.dng", tmp_path / "p.dng")
    sidecar = json.loads((SAMPLES / "soap_vmf.json").read_text())
    sidecar["camera"].pop("entry_px")
    (tmp_path / "p.json").write_text(json.dumps(sidecar))
    measurement = load_measurement(tmp_path / "p.dng")
    truth = json.loads((SAMPLES / "soap_vmf.truth.json").read_text())["scene"]["entry_px"]
    report = fit_families(measurement, ["vmf"], settings=FitSettings(photons=15_000, global_evaluations=10,
                                                                     local_evaluations=10))
    best = report.best
    assert best["entry_source"] == "fit"
    registered = np.array(measurement.registration.entry_px) * measurement.grid_scale + measurement.grid_offset
    assert np.subtract(best["entry_px"], registered) == pytest.approx(best["entry_shift_px"], abs=1e-9)
    error = float(np.hypot(*np.subtract(best["entry_px"], truth)))
    assert error < 0.5 and error < float(np.hypot(*(registered - truth)))
    assert FitReport.from_json(report.to_json()).best["entry_px"] == pytest.approx(best["entry_px"])


def test_a_given_entry_point_stays_where_the_sidecar_put_it():
    measurement = load_measurement(SAMPLES / "soap_hg.dng")
    result = _fake_result("hg", -1.0, 0.0)
    entry = selection.fitted_entry(measurement, {"status": result.status})
    assert entry == {"entry_px": pytest.approx([64.0, 95.5]), "entry_source": "sidecar",
                     "entry_shift_px": [0.0, 0.0]}


@pytest.mark.parametrize("rivals", [1, 2])
def test_a_rival_of_the_other_forward_kind_the_winners_polish_could_have_beaten_is_polished_too(monkeypatch, rivals):
    # stand-ins: vmf leads unpolished (-1000) and its polish gains 150; hg+vmf (an HG forward lobe)
    # then trails it by 190 in log L (380 in BIC), under RACE_GAIN_FACTOR x the gain (600 in BIC:
    # its own noisy optimum may cost it more), is polished, gains 300 and wins. vmf+iso (-1010), of
    # the kind that lost, trails the polished hg+vmf by 270 (549 in BIC), within 2 x the gain: with
    # two rivals per kind it is the vMF kind's second, polished to -800, still behind; with one (the
    # default) vmf was the kind's one. hg+iso (-1060), of the winner's kind, is left as it is; hg+hg
    # trails by 5,260, beyond any polish gain
    table = {"vmf": (-1000.0, -850.0), "hg+vmf": (-1040.0, -740.0), "vmf+iso": (-1010.0, -800.0),
             "hg+iso": (-1060.0, -600.0), "hg+hg": (-6000.0, -5000.0)}
    polished = []

    def fit_family(measurement, fam, settings=None, progress=None, polish=True, start=None):
        return _fake_result(fam.name, table[fam.name][0], 1.0)

    def polish_fit(measurement, fam, result, settings=None, progress=None, target_share=None, model=None):
        if target_share is not None:  # a rival's scout (_scouted_polish): as far as the stand-in polish
            return _scouted(replace(result, log_likelihood=table[fam.name][1]))
        polished.append(fam.name)
        return replace(result, log_likelihood=table[fam.name][1])

    monkeypatch.setattr(selection, "fit_family", fit_family)
    monkeypatch.setattr(selection, "polish_fit", polish_fit)
    # five families: the race's path (global optima 900-1,000 below the local ones: none is skipped;
    # vmf+iso's search ended above vmf's, else it would have collapsed onto it)
    monkeypatch.setattr(selection, "global_fit", lambda measurement, fam, settings=None, progress=None, start=None:
                        _fake_result(fam.name, table[fam.name][0] - (900.0 if fam.name == "vmf+iso" else 1000.0),
                                     1.0))
    monkeypatch.setattr(selection, "continue_fit", lambda measurement, fam, result, settings=None,
                        progress=None, polish=True, quiet=True: replace(result, log_likelihood=table[fam.name][0]))
    monkeypatch.setattr(selection, "refine_verification", lambda measurement, fam, result, factor=4: result)
    monkeypatch.setattr(selection, "POLISH_RIVALS_PER_KIND", rivals)
    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), list(table))
    assert polished == ["vmf", "hg+vmf", "vmf+iso"][:1 + rivals]
    assert report.best["family"] == "hg+vmf"
    by_name = {e["family"]: e for e in report.families}
    assert by_name["hg+vmf"]["status"]["polish_gain"] == pytest.approx(300.0)
    if rivals == 2:
        assert by_name["vmf+iso"]["status"]["polish_gain"] == pytest.approx(210.0)
    assert "polish_gain" not in by_name["hg+iso"]["status"] and "polish_gain" not in by_name["hg+hg"]["status"]


@pytest.mark.parametrize("stderr, vmf_shape, scouted, full, why", [
    (1.0, "teardrop", -1080.0, False, "beyond the full polish's reach"), (1.0, "teardrop", -990.0, True, None),
    (100.0, "teardrop", -1080.0, False, "answers alike the winner hg"), (100.0, "apple", -1080.0, True, None)])
def test_a_rivals_scout_decides_whether_its_full_polish_is_worth_it(monkeypatch, stderr, vmf_shape, scouted, full,
                                                                     why):
    # hg's polish gains 100 (-1000 -> -900), which owes vmf (-1100, 400 behind in BIC) a polish.
    # Errors of 1: its scout (a quarter of the photons) reaches -1080: a gain of 20, 360 behind in
    # BIC, beyond 2 x 2 x 20 + 2 se of reach: reported there, not polished in full. Or it reaches
    # -990 (gain 110, 180 behind, within 440): the full polish follows from the scout's end, and wins
    # (-880). Errors of 100: the scout's -1080 is within reach (2 x 2 x 20 + 2 x 283 = 646) and its
    # gain of 20 is no gain told from the noise (2 x hypot(100, 100) = 283); C-bar 0.005 and D_C 0.01
    # from hg, with hg's teardrop it answers alike hg and is reported at the scout's end (hg named);
    # with an apple it does not, and the full polish follows
    calls = []

    def polish_fit(measurement, fam, result, settings=None, progress=None, target_share=None, model=None):
        calls.append((fam.name, target_share))
        if fam.name == "hg":
            return replace(result, log_likelihood=-900.0, status={**result.status, "polish": {"method": "bobyqa"}})
        if target_share is not None:
            return _scouted(replace(result, log_likelihood=scouted))
        assert result.log_likelihood == scouted  # the full polish starts where the scout ended
        return replace(result, log_likelihood=-880.0, status={**result.status, "polish": {"method": "bobyqa"}})

    def fit_family(measurement, fam, settings=None, progress=None, polish=True, start=None):
        result = _fake_result(fam.name, {"hg": -1000.0, "vmf": -1100.0}[fam.name], stderr)
        mean_cosine, shape = (0.5, "teardrop") if fam.name == "hg" else (0.505, vmf_shape)
        return replace(result, mean_cosine=mean_cosine, D_C=1.4 + 2 * (mean_cosine - 0.5), status={
            **result.status, "predicted_shape": {"shape_class": shape, "confidence": 0.9, "back_trough": None}})

    monkeypatch.setattr(selection, "fit_family", fit_family)
    monkeypatch.setattr(selection, "polish_fit", polish_fit)
    monkeypatch.setattr(selection, "refine_verification", lambda measurement, fam, result, factor=4: result)
    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), ["hg", "vmf"])
    scout_share = selection.RIVAL_SCOUT_SHARE * selection.POLISH_TARGET_SHARE
    assert calls == [("hg", None), ("vmf", scout_share)] + ([("vmf", None)] if full else [])
    vmf = next(e for e in report.families if e["family"] == "vmf")
    if full:
        assert report.best["family"] == "vmf" and vmf["status"]["polish"]["scouted"]
    else:
        assert report.best["family"] == "hg" and vmf["status"]["polish"]["scout"]
        assert vmf["log_likelihood"] == scouted and vmf["status"]["polish_gain"] == pytest.approx(20.0)
        assert why in vmf["status"]["polish"]["message"]
        assert report.alike == (["vmf"] if stderr == 100.0 else [])


def test_a_rival_is_not_polished_when_the_winners_polish_gained_nothing(stand_in_fits):
    # hg's polish (the stand-in) gains nothing: vmf, within the noise of it, is refined, not polished
    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), ["hg", "vmf"])
    refined, polished = stand_in_fits
    assert polished == ["hg"] and sorted(refined) == ["hg", "vmf"]
    assert report.best["family"] == "hg"


def test_a_winner_the_refinement_puts_first_is_polished_even_when_its_kind_was_polished(monkeypatch):
    # hg+hg leads (-1000) and is polished (+100); hg+vmf (-1010), of its kind and size, is not
    # polished as a rival; their verification errors (100 each) leave them too close to call, and
    # the refined verification puts hg+vmf first (-800 against -950): the new winner is polished in turn
    table = {"hg+hg": (-1000.0, -900.0, -950.0), "hg+vmf": (-1010.0, -800.0, -800.0)}
    polished = []

    def fit_family(measurement, fam, settings=None, progress=None, polish=True, start=None):
        return _fake_result(fam.name, table[fam.name][0], 100.0)

    def polish_fit(measurement, fam, result, settings=None, progress=None, target_share=None, model=None):
        if target_share is not None:  # a rival's scout (_scouted_polish): as far as the stand-in polish
            return _scouted(replace(result, log_likelihood=table[fam.name][1] if fam.name == "hg+hg" else result.log_likelihood + 5.0))
        polished.append(fam.name)
        return replace(result, log_likelihood=table[fam.name][1] if fam.name == "hg+hg" else result.log_likelihood + 5.0)

    def refine_verification(measurement, fam, result, factor=4):
        return replace(result, log_likelihood=table[fam.name][2], log_likelihood_stderr=1.0)

    monkeypatch.setattr(selection, "fit_family", fit_family)
    monkeypatch.setattr(selection, "polish_fit", polish_fit)
    monkeypatch.setattr(selection, "refine_verification", refine_verification)
    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), list(table))
    assert polished == ["hg+hg", "hg+vmf"]
    assert report.best["family"] == "hg+vmf"


@pytest.mark.parametrize("lead, winner", [(200.0, "hg"), (2000.0, "hg+iso")])
def test_the_simplest_family_of_the_leaders_kind_wins_when_the_data_cannot_tell_them_apart(monkeypatch, lead,
                                                                                          winner):
    # stand-ins: hg+iso leads hg by `lead` in log L, the verification errors 300 each (2 se of the
    # BIC difference: 1,697). Ahead by 200 (400 - 11 in BIC) it is within the noise: hg, nested in
    # it, wins, is the one polished, and hg+iso is reported as indistinguishable. Ahead by 2,000 it
    # wins. vmf (the other kind) trails both by far and is never polished.
    table = {"hg": -10_000.0, "hg+iso": -10_000.0 + lead, "vmf": -50_000.0}
    polished = []

    def fit_family(measurement, fam, settings=None, progress=None, polish=True, start=None):
        return _fake_result(fam.name, table[fam.name], 300.0)

    def polish_fit(measurement, fam, result, settings=None, progress=None, target_share=None, model=None):
        if target_share is not None:  # a rival's scout (_scouted_polish): as far as the stand-in polish
            return _scouted(replace(result, log_likelihood=result.log_likelihood + 10.0))
        polished.append(fam.name)
        return replace(result, log_likelihood=result.log_likelihood + 10.0)

    monkeypatch.setattr(selection, "fit_family", fit_family)
    monkeypatch.setattr(selection, "polish_fit", polish_fit)
    monkeypatch.setattr(selection, "refine_verification", lambda measurement, fam, result, factor=4: result)
    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), list(table))
    assert polished == [winner]
    assert report.best["family"] == winner
    assert report.families[0]["family"] == "hg+iso"  # the BIC order is kept
    assert report.indistinguishable == (["hg+iso"] if winner == "hg" else [])
    assert report.predicted_shape_class == "teardrop"


def test_a_larger_family_of_the_winners_kind_trailing_within_the_noise_is_not_refined(stand_in_fits, monkeypatch):
    # hg leads; hg+iso (of its kind, one parameter more) trails by 20 in BIC with an error of 28:
    # refined it could only turn out worse (or jump ahead by twice the error), so it is reported as
    # indistinguishable unrefined; vmf, of the other kind and as close, is refined with the winner
    import fitting.model_selection as ms

    table = {"hg": -1000.0, "hg+iso": -1004.5, "vmf": -1010.0}
    refined = []
    monkeypatch.setattr(ms, "fit_family", lambda measurement, fam, settings=None, progress=None, polish=True, start=None:
                        _fake_result(fam.name, table[fam.name], 5.0))
    monkeypatch.setattr(ms, "refine_verification", lambda measurement, fam, result, factor=4:
                        refined.append(fam.name) or result)
    # (the stand-in's refinement changes nothing: vmf stays too close, refined in every round)
    for names, expected in ((["hg", "hg+iso"], []), (["hg", "hg+iso", "vmf"], sorted(["hg", "vmf"] * ms.REFINE_ROUNDS))):
        refined.clear()
        report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), names)
        assert report.best["family"] == "hg"
        assert sorted(refined) == expected
        assert "hg+iso" in report.indistinguishable


def _refinement_run(monkeypatch, table, answers=None) -> tuple[list[str], FitReport]:
    """fit_families over ``table`` (name: (log L, se, verification photons)) with stand-in fits; a
    refinement halves the error and quadruples the photons, the log-likelihood unchanged.
    ``answers`` (name: (C-bar, D_C, the render's shape class)) gives stand-ins their appearance."""
    refined = []

    def fit_family(measurement, fam, settings=None, progress=None, polish=True, start=None):
        value, stderr, photons = table[fam.name]
        result = _fake_result(fam.name, value, stderr)
        result = replace(result, status={**result.status, "verification_photons": photons})
        if answers is not None:
            mean_cosine, d_c, shape = answers[fam.name]
            result = replace(result, mean_cosine=mean_cosine, D_C=d_c, status={**result.status, "predicted_shape": {
                "shape_class": shape, "confidence": 0.9, "back_trough": 1.0 if shape == "apple" else 0.0}})
        return result

    def refine_verification(measurement, fam, result, factor=4):
        refined.append(fam.name)
        return replace(result, log_likelihood_stderr=result.log_likelihood_stderr / 2, status={
            **result.status, "verification_photons": factor * result.status["verification_photons"]})

    monkeypatch.setattr(selection, "fit_family", fit_family)
    monkeypatch.setattr(selection, "polish_fit", lambda measurement, fam, result, settings=None, progress=None, target_share=None, model=None: result)
    monkeypatch.setattr(selection, "refine_verification", refine_verification)
    return refined, fit_families(load_measurement(SAMPLES / "soap_hg.dng"), list(table))


@pytest.mark.parametrize("hg, expected", [
    # hg se 130, vmf+vmf se 180, both at 480k photons, 350 apart in log L (on the soap_hg sample's 9,189
    # pixels dBIC 718, 708 over the 10, against 4 x hypot(130, 180) = 888): vmf+vmf's 4x render alone would
    # tell them apart (4 x hypot(130, 90) = 632), hg's alone would not (766)
    ((130.0, 480_000), ["vmf+vmf"]),
    # hg se 160: neither alone would (4 x hypot(160, 90) = 734, 4 x hypot(80, 180) = 788), both would (482):
    # both in one round
    ((160.0, 480_000), ["hg", "vmf+vmf"]),
    # hg at the verification's cap (256 x 30,000 photons), se 160: vmf+vmf alone, twice (at se 90 the
    # difference is still within the noise; at 45, 4 x hypot(160, 45) = 665 tells them apart)
    ((160.0, 7_680_000), ["vmf+vmf", "vmf+vmf"]),
])
def test_a_close_call_refines_the_fewest_photons_that_would_tell_its_members_apart(monkeypatch, hg, expected):
    refined, report = _refinement_run(monkeypatch, {"hg": (-1000.0, *hg), "vmf+vmf": (-1350.0, 180.0, 480_000)})
    assert refined == expected
    assert report.best["family"] == "hg"
    assert report.indistinguishable == []


def test_a_close_call_with_no_refinement_that_would_decide_it_refines_by_variance_per_photon(monkeypatch):
    # hg (se 150) and vmf+vmf (se 340) at 480k, 300 apart (608 over the 10 in BIC): no 4x refinement tells
    # them apart (vmf+vmf's 907, hg's 1,393, both 743); vmf+vmf's removes the most variance per photon and
    # hg's under half of it: vmf+vmf alone (se 170); then neither alone would (690, 743) and both would (453)
    refined, report = _refinement_run(monkeypatch, {"hg": (-1000.0, 150.0, 480_000),
                                                   "vmf+vmf": (-1300.0, 340.0, 480_000)})
    assert refined == ["vmf+vmf", "hg", "vmf+vmf"]
    assert report.indistinguishable == []


@pytest.mark.parametrize("mimic, alike", [
    ((0.4949, 1.3863, "teardrop"), True),  # the polished vmf+vmf of the soap benchmark truth, seed 1
    ((0.4949, 1.3500, "teardrop"), False),  # D_C 0.063 from hg's
    ((0.4700, 1.4129, "teardrop"), False),  # C-bar 0.029 from hg's
    ((0.4949, 1.3863, "apple"), False),  # the other shape class
])
def test_a_close_call_between_the_kinds_that_answer_alike_is_not_refined_and_the_simpler_is_named(
        monkeypatch, mimic, alike):
    # vmf+vmf leads hg by 100 in log L, errors 300 each: within the noise. hg's answer: C-bar 0.4986,
    # D_C 1.4129 (hg:0.4986), a teardrop. Alike (C-bar within 0.015, D_C within 0.03, one shape class),
    # more photons could tell the two phase functions apart but not their appearance: hg, the simpler,
    # is named and vmf+vmf reported as indistinguishable, unrefined. Otherwise the close call is refined
    # and the leader, of the other kind, stays the winner.
    from slabfit.fit_pipeline import race_notes

    refined, report = _refinement_run(monkeypatch, {"hg": (-1000.0, 300.0, 480_000),
                                                   "vmf+vmf": (-900.0, 300.0, 480_000)},
                                      answers={"hg": (0.4986, 1.4129, "teardrop"), "vmf+vmf": mimic})
    assert report.families[0]["family"] == "vmf+vmf"  # the BIC order is kept
    assert report.indistinguishable == ["vmf+vmf" if alike else "hg"]
    if alike:
        assert refined == []
        assert report.best["family"] == "hg"
        assert report.alike == ["vmf+vmf"]
        assert any("answering alike hg" in note and note.endswith("vmf+vmf") for note in race_notes(report))
    else:
        assert "hg" in refined and "vmf+vmf" in refined
        assert report.best["family"] == "vmf+vmf"
        assert report.alike == []
    assert FitReport.from_json(report.to_json()).alike == report.alike


def test_the_winners_shape_class_is_its_verification_renders_not_a_second_render(monkeypatch):
    # the verification records its render's class (fitting.optimise.ForwardModel.shape); the prediction
    # reads it back rather than tracing the same render again (same photons and seed), and agrees
    # with the prediction rendered afresh
    from dataclasses import asdict

    import fitting.optimise as optimise
    from fitting.optimise import VERIFY_PHOTONS_FACTOR, VERIFY_SEED_OFFSET, ForwardModel, verify_fit

    measurement = load_measurement(SAMPLES / "wax_vmf.dng")  # truth vmf:10: an apple
    fam = family("vmf")
    settings = FitSettings()
    verified = verify_fit(ForwardModel(measurement, fam), _fake_result("vmf", 0.0, 0.0, [10.0]),
                          VERIFY_PHOTONS_FACTOR * settings.photons, settings.seed + VERIFY_SEED_OFFSET)
    traced = []
    real = optimise.render_slab
    monkeypatch.setattr(optimise, "render_slab", lambda *args, **kwargs: traced.append(1) or real(*args, **kwargs))
    recorded = selection.predicted_shape(measurement, fam, asdict(verified))
    assert traced == []
    fresh = selection.predicted_shape(measurement, fam, {"parameters": verified.parameters})
    assert traced == [1]
    assert recorded.shape_class == fresh.shape_class == "apple"
    assert recorded.back_trough == pytest.approx(fresh.back_trough, rel=1e-6)


def test_a_family_at_its_nested_lobes_optimum_is_refined_through_its_lobes_render(monkeypatch):
    # vmf+vmf leads hg within the noise; hg+iso's own fit (-5000) is below hg's, so it is reported at hg's
    # optimum, scored by hg's render: refining the close call re-verifies hg, never hg+iso's own fit
    refined, report = _refinement_run(monkeypatch, {"hg": (-1000.0, 300.0, 480_000),
                                                   "hg+iso": (-5000.0, 300.0, 480_000),
                                                   "vmf+vmf": (-900.0, 100.0, 480_000)})
    assert "hg" in refined and "hg+iso" not in refined
    assert report.best["family"] == "vmf+vmf"
    assert {"hg", "hg+iso"} <= set(report.indistinguishable)


def test_the_global_search_renders_its_start_first(monkeypatch):
    # a two-component family's screen scores its start first (its nested lobe's optimum, w = 1, up to
    # the unit box's 1e-6 clip) and races it too, so its global optimum is no worse on the race's render
    import numpy as np
    from fitting import optimise

    seen = []
    original = optimise.ForwardModel.render

    def render(self, values, photons, seed):
        seen.append((np.array(values, dtype=float), photons))
        return original(self, values, photons, seed)

    monkeypatch.setattr(optimise.ForwardModel, "render", render)
    fam = family("hg+iso")
    start = fam.values_at_nested([0.5])
    settings = FitSettings(photons=2_000)
    result = optimise.global_fit(load_measurement(SAMPLES / "soap_hg.dng"), fam, settings, verify=False, start=start)
    assert result.status["global"]["method"] == "appearance_screen"
    points, raced = optimise.appearance_screen_size(fam.dimension)
    assert len(seen) <= 1 + points + 1 + raced
    np.testing.assert_allclose(seen[0][0], start, atol=1e-5)
    race = [v for v, photons in seen if photons == optimise.SCREEN_RACE_PHOTONS_FACTOR * settings.photons]
    np.testing.assert_allclose(race[0], start, atol=1e-5)


def test_the_cli_and_the_report_say_which_families_sit_at_their_lobes_optimum(stand_in_fits):
    # hg+iso's own fit (-5000) ended below hg's: the report lists it as at hg's optimum
    from slabfit.fit_pipeline import race_notes

    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), ["hg", "vmf", "hg+iso"])
    assert report.at_nested_lobe == {"hg+iso": "hg"}
    assert report.not_refined == []
    assert race_notes(report) == ["at their single lobe's optimum (w = 1; their own fits found no better "
                                  "mixture): hg+iso (hg)"]
    assert FitReport.from_json(report.to_json()).at_nested_lobe == {"hg+iso": "hg"}


def test_a_simpler_family_trailing_the_other_kinds_best_is_not_chosen_for_the_leaders_kind():
    # wax_mix at the default budget (benchmarks/results/fit_wax_mix_basins.md): the noisy hg+hg
    # verification led (-27,713 +- 5,465), vmf+hg followed (-30,699 +- 680) and hg+iso, simpler and
    # of the leader's kind, trailed both (-34,629 +- 6,320) but was within the noise of the leader,
    # so it won. A family behind the other kind's best is no answer for the leader's kind: hg+hg wins
    results = {"hg+hg": _fake_result("hg+hg", -27_713.0, 5_465.0), "vmf+hg": _fake_result("vmf+hg", -30_699.0, 680.0),
               "hg+iso": _fake_result("hg+iso", -34_629.0, 6_320.0)}
    families = {name: family(name) for name in results}
    entries = selection._ranked(results, families, 36_000)
    assert [e["family"] for e in entries] == ["hg+hg", "vmf+hg", "hg+iso"]
    assert set(selection._too_close(entries)) == {"vmf+hg", "hg+iso"}
    assert selection._chosen(entries, families)["family"] == "hg+hg"
    # ahead of vmf+hg, the simpler hg+iso is the leader's kind's answer again
    results["hg+iso"] = _fake_result("hg+iso", -29_000.0, 6_320.0)
    entries = selection._ranked(results, families, 36_000)
    assert selection._chosen(entries, families)["family"] == "hg+iso"


def test_the_rival_polished_is_the_other_kinds_best_by_its_bics_upper_bound(monkeypatch):
    # hg leads and its polish gains 400; of the vMF-forward rivals within reach, both of three
    # parameters, vmf+vmf is ahead by its point estimate (-1,050) but noisy (+- 600), vmf+hg 50
    # behind it with an error of 10: by their BICs' upper bounds (+ 2 se) vmf+hg is the better, and
    # the one polished first; its polish (+1,000) puts it first, so no other vMF rival is polished
    table = {"hg": (-1000.0, 5.0), "vmf+vmf": (-1050.0, 600.0), "vmf+hg": (-1100.0, 10.0), "vmf": (-9000.0, 5.0)}
    gains = {"hg": 400.0, "vmf+hg": 1000.0}
    polished = []

    def polish_fit(measurement, fam, result, settings=None, progress=None, target_share=None, model=None):
        if target_share is not None:  # a rival's scout (_scouted_polish): as far as the stand-in polish
            return _scouted(replace(result, log_likelihood=result.log_likelihood + gains.get(fam.name, 0.0)))
        polished.append(fam.name)
        return replace(result, log_likelihood=result.log_likelihood + gains.get(fam.name, 0.0))

    monkeypatch.setattr(selection, "fit_family", lambda measurement, fam, settings=None, progress=None, polish=True,
                        start=None: _fake_result(fam.name, *table[fam.name]))
    monkeypatch.setattr(selection, "polish_fit", polish_fit)
    monkeypatch.setattr(selection, "refine_verification", lambda measurement, fam, result, factor=4: result)
    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), ["hg", "vmf+vmf", "vmf+hg"])
    assert polished == ["hg", "vmf+hg"]
    assert report.best["family"] == "vmf+hg"


def test_the_other_kinds_most_general_family_is_its_rival_and_the_race_gains_owe_it_a_polish(monkeypatch):
    # session 16 on wax_mix (truth 0.9*vmf:25+0.1*hg:-0.3), log L at 7.68M photons: the race left
    # hg+hg first (-28,598 +- 243), vmf+iso at -32,772 +- 552 and vmf+hg at -35,852 +- 323, its local
    # stage 24,000 above its global optimum; hg+hg's polish was not kept (no gain), so no rival was
    # owed one, and the winner was 0.061 off in D_C. Polished, vmf+iso reaches -31,579 and vmf+hg
    # -26,928 +- 203 (D_C 0.029 off): the local stages' gains owe the other kind a polish, and its
    # most general family (vmf+hg holds vmf+iso at g_b = 0) is the one polished, not the smaller
    # one its local stage's luck put ahead. vmf's global optimum (-116,003) trails beyond any gain
    # (the race skips it)
    table = {"hg+hg": (-52_000.0, -28_598.0, 243.0, -28_598.0), "vmf+iso": (-48_000.0, -32_772.0, 552.0, -31_579.0),
             "vmf+hg": (-60_000.0, -35_852.0, 323.0, -26_928.0), "vmf": (-116_003.0, None, 2702.0, None)}
    report, polished = _race_and_polishes(monkeypatch, table)
    by_name = {e["family"]: e for e in report.families}
    assert by_name["vmf"]["status"]["local"]["skipped"]
    assert by_name["vmf+hg"]["status"]["local"]["gain"] == pytest.approx(24_148.0)
    assert polished == ["hg+hg", "vmf+hg"]
    assert report.best["family"] == "vmf+hg" and report.indistinguishable == []


@pytest.mark.parametrize("hg_local, order", [(-55_400.0, ["vmf+vmf", "hg"]), (-55_178.0, ["hg", "vmf+vmf"])])
def test_a_rival_reported_at_its_nested_lobes_optimum_has_its_lobe_polished_in_its_place(monkeypatch, hg_local,
                                                                                          order):
    # session 22, the 256 x 256 soap benchmark truth (hg:0.5) with seed 3, log L at 7.68M photons:
    # vmf+vmf led the race and was polished (-55,106); the HG kind's most general refined family
    # hg+vmf ended below hg (-55,178, unpolished), so it is reported at hg's optimum: polishing hg+vmf
    # from its own local optimum left it there, and the wrong kind won. hg, the point that family's
    # report stands on, is polished instead (-54,880) and wins. With hg's local optimum at -55,400
    # (473 behind in BIC, beyond 10 + 2 se = 379) vmf+vmf is polished first and hg as its rival's
    # lobe; at session 22's -55,178 the data cannot tell hg from the leader, and hg, the simpler, is
    # polished first (selection._first_polished), then vmf+vmf as its rival: hg wins either way
    table = {"vmf+vmf": (-56_000.0, -55_150.0, 60.0, -55_106.0), "hg": (-55_500.0, hg_local, 70.0, -54_880.0),
             "hg+vmf": (-57_000.0, -56_500.0, 80.0, -55_300.0), "vmf": (-58_500.0, -58_226.0, 277.0, None)}
    report, polished = _race_and_polishes(monkeypatch, table)
    assert polished == order
    by_name = {e["family"]: e for e in report.families}
    assert report.best["family"] == "hg" and by_name["hg"]["log_likelihood"] == -54_880.0
    assert by_name["hg+vmf"]["status"]["nested_floor"]["lobe"] == "hg"


def test_a_stage_with_no_likelihood_owes_no_gain_and_no_inf_reaches_the_report(monkeypatch):
    # vmf+iso's local stage ends with no likelihood (-inf: every render of its verification
    # failed): the difference to its global optimum is no gain to allow for (an infinite one would
    # owe every rival a polish), and it is reported at its lobe vmf's optimum with its own
    # log-likelihood None, not -inf: the report's JSON holds no NaN or inf
    table = {"hg": (-1_500.0, -1_000.0), "vmf": (-2_500.0, -2_000.0), "vmf+iso": (-1_700.0, -math.inf),
             "hg+iso": (-1_600.0, -1_100.0)}
    monkeypatch.setattr(selection, "global_fit", lambda measurement, fam, settings=None, progress=None, start=None:
                        _fake_result(fam.name, table[fam.name][0], 5.0))
    monkeypatch.setattr(selection, "continue_fit", lambda measurement, fam, result, settings=None,
                        progress=None, polish=True, quiet=True: replace(result, log_likelihood=table[fam.name][1]))
    monkeypatch.setattr(selection, "polish_fit", lambda measurement, fam, result, settings=None, progress=None, target_share=None, model=None: result)
    monkeypatch.setattr(selection, "refine_verification", lambda measurement, fam, result, factor=4: result)
    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), list(table))
    by_name = {e["family"]: e for e in report.families}
    assert "skipped" not in by_name["vmf+iso"]["status"].get("local", {})  # its local stage ran
    assert "gain" not in by_name["vmf+iso"]["status"].get("local", {})
    assert by_name["hg"]["status"]["local"]["gain"] == pytest.approx(500.0)
    assert by_name["vmf+iso"]["status"]["nested_floor"]["own_log_likelihood"] is None
    assert by_name["vmf+iso"]["log_likelihood"] == -2_000.0
    text = report.to_json()
    assert "Infinity" not in text and "NaN" not in text, [part for part in text.split(",") if "Infinity" in part]


@pytest.mark.parametrize("name, expected", [("wax_vmf", "apple"), ("wax_mix", "teardrop"), ("soap_hg", "teardrop")])
def test_the_winner_predicts_the_shape_class_of_its_own_renders_glow(name, expected):
    # at each sample's truth: wax vmf:10 wraps light round the entry point (an apple, Fig. 3); in
    # wax_mix (0.9 vmf:25 + 0.1 hg:-0.3) the backward share fills the trough in, and the sample's
    # contours say teardrop (0.88), as a class by family ("apple" for any forward vMF lobe) did not
    import json

    from acquisition.contour_report import measure_contours
    from renderer.phase import parse_phase
    from renderer.phase.families import family_of

    measurement = load_measurement(SAMPLES / f"{name}.dng")
    fam, values = family_of(parse_phase(json.loads((SAMPLES / f"{name}.truth.json").read_text())["phase"]))
    entry = {"parameters": dict(zip(fam.names, map(float, values)))}
    predicted = selection.predicted_shape(measurement, family(fam.name), entry)
    assert predicted.shape_class == expected == measure_contours(measurement).shape.shape_class


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="all eight families on wax_mix take ~13 minutes: SLABFIT_SLOW=full")
def test_all_families_on_the_two_lobe_wax_sample_agree_with_its_contours_on_resolved_numbers():
    # wax_mix: truth 0.9*vmf:25+0.1*hg:-0.3, a teardrop glow (the backward share fills the trough).
    # Before session 15 the 480k-photon verifications of the HG-forward fits (errors 5,000-10,000
    # in log L) made every family indistinguishable and the simplest of the luckiest kind won
    # (hg+iso, D_C 0.103 off; with two refinement rounds alone hg+hg, 0.130 off). With quiet
    # verifications (fitting.optimise.verify_quietly), the polish guard and the render's shape
    # class, measured in session 15: hg+hg (0.929 hg:0.919 + 0.071 hg:-0.41) at -28,597 +- 243, every
    # other family >= 8,300 behind in BIC; C-bar 0.009 and D_C 0.061 off (562 s): the truth's family
    # vmf+hg, left at its local optimum, was never polished. Since session 16 the race's local gains
    # owe the other kind's most general family a polish: vmf+hg (0.911 vmf:20.1 + 0.089 hg:-0.45)
    # wins at -26,288 +- 297, 4,618 ahead in BIC; C-bar 0.008 and D_C 0.039 off (796 s). Session 22:
    # with 3 response-surface rounds vmf+hg's polish stopped 4,900 below the truth's point and hg+hg won
    # (D_C 0.060 off, 533 s); with at least 6, vmf+hg (0.905 vmf:21.6 + 0.095 hg:-0.38) wins at
    # -25,030 +- 248, 7,133 ahead in BIC; C-bar 0.0065 and D_C 0.042 off (587 s)
    import json

    from acquisition.contour_report import measure_contours
    from renderer.phase import parse_phase

    measurement = load_measurement(SAMPLES / "wax_mix.dng")
    truth = parse_phase(json.loads((SAMPLES / "wax_mix.truth.json").read_text())["phase"])
    contours = measure_contours(measurement).shape.shape_class
    report = fit_families(measurement, settings=FitSettings(), shape_class=contours)
    assert contours == "teardrop" and report.shape_agrees is True
    assert abs(report.best["mean_cosine"] - truth.mean_cosine) <= 0.02
    assert abs(report.best["D_C"] - truth.D_C) <= 0.05
    winner_kind = next(e for e in report.families if e["family"] == report.best["family"])["has_vmf_forward_lobe"]
    assert all(e["has_vmf_forward_lobe"] == winner_kind for e in report.families
               if e["family"] in report.indistinguishable)


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="all eight families on a wax sample take 6-10 minutes: SLABFIT_SLOW=full")
@pytest.mark.parametrize("name, contours", [("wax_hg", "teardrop"), ("wax_vmf", "apple")])
def test_all_families_on_a_single_lobe_wax_sample_choose_the_truths_kind_and_appearance(name, contours):
    # measured in session 16 (728af67+): wax_hg (truth hg:0.9) chose hg:0.8999 (D_C 0.0014 off, 579 s):
    # the race put vmf+vmf first and left hg at a local optimum (hg:0.865, 42,000 in log L below its
    # polished fit); the race's local gains owed hg a polish. The session-15 code (d8218ae), whose
    # rivals were owed polishes by the winner's polish gain alone (vmf+vmf's: 398), chose vmf+vmf
    # (0.955 vmf:15.4 + 0.045 vmf:-0.19: the wrong kind, D_C 0.192 off). wax_vmf (truth vmf:10, an
    # apple) chose vmf:10.01 (D_C 0.0013 off, 337 s), hg 2e7 behind in BIC
    import json

    from acquisition.contour_report import measure_contours
    from renderer.phase import parse_phase

    measurement = load_measurement(SAMPLES / f"{name}.dng")
    truth = parse_phase(json.loads((SAMPLES / f"{name}.truth.json").read_text())["phase"])
    assert measure_contours(measurement).shape.shape_class == contours
    report = fit_families(measurement, settings=FitSettings(), shape_class=contours)
    winner = next(e for e in report.families if e["family"] == report.best["family"])
    assert winner["has_vmf_forward_lobe"] == (name == "wax_vmf")
    assert report.shape_agrees is True
    assert abs(report.best["mean_cosine"] - truth.mean_cosine) <= 0.02
    assert abs(report.best["D_C"] - truth.D_C) <= 0.05


def test_a_rival_quiet_enough_for_its_scout_is_probed_once_for_both_polishes(monkeypatch):
    # soap_hg's hg at the truth with a 480k-photon local stage: its render is quieter than both the
    # scout's and the full polish's targets, so neither polishes; they share one forward model, so
    # the full polish's probe is the scout's render again rather than a second trace (session 20's
    # note: the same render traced twice, ~0.15 s at the default budget's 60k photons)
    import fitting.optimise as optimise

    traced = []
    real = optimise.render_slab
    monkeypatch.setattr(optimise, "render_slab", lambda *args, **kwargs: traced.append(1) or real(*args, **kwargs))
    hg = family("hg")
    local = optimise._result(hg, hg.to_unit([0.5]), True, {"local": {"photons": 480_000}}, 0, 0.0)
    fit = selection._scouted_polish(load_measurement(SAMPLES / "soap_hg.dng"), hg, local,
                                    {"bic": 0.0, "log_likelihood_stderr": 0.0},
                                    optimise.FitSettings(photons=480_000 // optimise.LOCAL_PHOTONS_FACTOR), 16_384, None)
    assert "polish" not in fit.status and fit.parameters == local.parameters
    assert len(traced) == 1


@pytest.mark.parametrize("searched", [False, True])
def test_a_family_whose_local_stage_searched_nothing_owes_no_rival_a_polish_by_its_verifications_noise(
        monkeypatch, searched):
    # vmf+vmf's global optimum (a screen about C-bar, fitting.optimise) is verified again at 16x
    # without a local search: its 40 in log L "gained" is the two verifications' noise, no local
    # gain. The largest real gain is vmf's local stage's, 10, so vmf+vmf, 60 behind the polished hg
    # in log L (~140 in BIC), is beyond 2 x 2 x 10 + 2 se: not polished. Had its local stage
    # searched, its gain of 40 would owe it a polish (2 x 2 x 40 = 160, + 2 se)
    table = {"hg": (-1000.0, -995.0, -990.0), "vmf": (-1300.0, -1290.0, -1290.0),
             "hg+iso": (-2000.0, -2000.0, -2000.0), "vmf+vmf": (-1090.0, -1050.0, -1040.0)}
    polished = []

    def global_fit(measurement, fam, settings=None, progress=None, verify=True, start=None):
        return _fake_result(fam.name, table[fam.name][0], 5.0)

    def continue_fit(measurement, fam, result, settings=None, progress=None, polish=True, quiet=True):
        local = {"code": 1, "photons": 60_000, **({} if searched or fam.name != "vmf+vmf" else {"searched": False})}
        return replace(result, log_likelihood=table[fam.name][1], status={**result.status, "local": local})

    def polish_fit(measurement, fam, result, settings=None, progress=None, target_share=None, model=None):
        fit = replace(result, log_likelihood=table[fam.name][2])
        if target_share is not None:  # a rival's scout: as far as the full polish
            return _scouted(fit)
        polished.append(fam.name)
        return fit

    monkeypatch.setattr(selection, "global_fit", global_fit)
    monkeypatch.setattr(selection, "continue_fit", continue_fit)
    monkeypatch.setattr(selection, "polish_fit", polish_fit)
    monkeypatch.setattr(selection, "refine_verification", lambda measurement, fam, result, factor=4: result)
    report = fit_families(load_measurement(SAMPLES / "soap_hg.dng"), list(table))
    by_name = {e["family"]: e for e in report.families}
    assert ("gain" in by_name["vmf+vmf"]["status"]["local"]) == searched
    assert report.best["family"] == "hg" and polished[0] == "hg"
    assert ("polish_gain" in by_name["vmf+vmf"]["status"]) == searched


def test_with_the_medium_a_mixture_starts_at_its_lobes_local_optimum_and_the_lobe_is_refined_once(monkeypatch):
    # a mixture's screen holds the medium where its lobe's local stage puts it (fitting.optimise.global_fit);
    # among all families that lobe's local fit is the race's too, not a second run of the same stage
    def medium_result(name, log_likelihood, g):
        fam = family(name, fit_medium=True)
        values = fam.values_at_nested([g, 0.9, 0.008]) if fam.nested_lobe else [g, 0.9, 0.008]
        return replace(_fake_result("hg", log_likelihood, 5.0), family=name,
                       parameters=dict(zip(fam.names, map(float, values))), phase=fam.phase(values).to_spec())

    starts, refined = {}, []

    def global_fit(measurement, fam, settings=None, progress=None, verify=True, start=None):
        starts[fam.name] = start
        return medium_result(fam.name, -2000.0, 0.1)  # the global stage's lobe: g 0.1

    def continue_fit(measurement, fam, result, settings=None, progress=None, polish=True, quiet=True):
        assert not polish
        refined.append(fam.name)
        return medium_result(fam.name, -1000.0, 0.3)  # its local stage: g 0.3

    monkeypatch.setattr(selection, "global_fit", global_fit)
    monkeypatch.setattr(selection, "continue_fit", continue_fit)
    monkeypatch.setattr(optimise, "continue_fit", continue_fit)  # the lobe's local stage: refine_nested_lobe
    monkeypatch.setattr(selection, "polish_fit", lambda measurement, fam, result, settings=None, progress=None,
                        target_share=None, model=None: result)
    monkeypatch.setattr(selection, "refine_verification", lambda measurement, fam, result, factor=4: result)
    names = ["hg", "vmf", "hg+iso", "hg+hg"]
    fit_families(load_measurement(SAMPLES / "soap_hg.dng"), names, fit_medium=True)
    assert refined.count("hg") == 1 and refined.count("vmf") == 1
    assert starts["hg"] is None and starts["vmf"] is None
    for name in ("hg+iso", "hg+hg"):
        fam = family(name, fit_medium=True)
        assert list(starts[name]) == pytest.approx(fam.values_at_nested([0.3, 0.9, 0.008]))
