"""The report's claim verdicts, decided from synthetic reproduce metrics (each way)."""

from __future__ import annotations

import copy

import pytest

from exo_pin import report


def _m1(rms):
    return {"tracking_rms_rad": [rms] * 6, "tracking_max_rad": [2 * rms] * 6, "u_rms_V": [0.5] * 6}


def _m2(force, chatter, phase):
    frames = ("back", "r_cuff") if phase == "LSP" else ("back",)
    return {
        "force_rms": {f: [force, 0.0, 0.1] for f in frames},
        "force_max": {f: [2 * force, 0.0, 0.2] for f in frames},
        "chatter": {f: [chatter, 0.0, 0.0] for f in frames},
        "tracking_rms_rad": [1e-3] * 6,
    }


def _doc():
    """Every claim holds: C2 tracks 10x better, FARC+C2's force is 10x smaller, changes less
    under load, and FARC+C1's chatter rises with damping while FARC+C2's does not."""
    doc = {"meta": {"duration_s": 8.0, "dt_s": 1e-4, "steady_from_s": 4.0, "gains": {}}}
    doc["set1"] = {ph: {"C1": _m1(1e-2), "C2": _m1(1e-3)} for ph in ("LSP", "DSP")}
    forces = {"set2": (25.0, 2.5), "set3": (25.5, 2.51), "set4": (25.0, 2.5)}
    chatter = {"set2": (1e-4, 1e-7), "set3": (1e-4, 1e-7), "set4": (4e-4, 1.1e-7)}
    for s in ("set2", "set3", "set4"):
        doc[s] = {
            ph: {
                "FARC+C1": _m2(forces[s][0], chatter[s][0], ph),
                "FARC+C2": _m2(forces[s][1], chatter[s][1], ph),
            }
            for ph in ("LSP", "DSP")
        }
    return doc


def _verdicts(doc):
    return {(c.key, c.phase): c.holds for c in report.evaluate_claims(doc)}


def test_every_claim_holds_on_numbers_that_show_it():
    v = _verdicts(_doc())
    assert len(v) == 8 and all(v.values()), v


@pytest.mark.parametrize(
    "edit, claim",
    [
        (lambda d: d["set1"]["DSP"].update(C2=_m1(2e-2)), ("a", "DSP")),
        (
            lambda d: [d[s]["LSP"].update({"FARC+C2": _m2(30.0, 1e-7, "LSP")}) for s in ("set2", "set3")],
            ("b", "LSP"),
        ),
        (lambda d: d["set3"]["DSP"].update({"FARC+C2": _m2(3.5, 1e-7, "DSP")}), ("c", "DSP")),
        (lambda d: d["set4"]["LSP"].update({"FARC+C2": _m2(2.5, 9e-4, "LSP")}), ("d", "LSP")),
        (lambda d: d["set4"]["DSP"].update({"FARC+C1": _m2(25.0, 5e-5, "DSP")}), ("d", "DSP")),
    ],
)
def test_a_claim_fails_when_its_numbers_say_so(edit, claim):
    doc = copy.deepcopy(_doc())
    edit(doc)
    claims = {(c.key, c.phase): c for c in report.evaluate_claims(doc)}
    assert claims[claim].holds is False, f"claim {claim} should not hold"
    assert claims[claim].note, f"claim {claim}: a failed claim needs its sentence"
    others = [k for k, c in claims.items() if k != claim and c.holds is not True]
    assert not others, f"only {claim} should change, also {others}"


def test_a_failed_run_leaves_its_claims_unevaluated_with_the_error():
    doc = copy.deepcopy(_doc())
    doc["set2"]["LSP"]["FARC+C1"]["error"] = "chamber pressure out of range at t=3.2 s"
    claims = {(c.key, c.phase): c for c in report.evaluate_claims(doc)}
    assert claims[("b", "LSP")].holds is None
    assert "3.2" in claims[("b", "LSP")].note


def test_report_puts_the_chatter_into_proportion():
    text = report.render_report(_doc())
    assert "Remarks on scale" in text
    # FARC+C1 Set 4: 0.4 mN of chatter on a 25 N force = 16 ppm
    assert "0.4 mN above 20 Hz on a back force of 25 N RMS (16 ppm)" in text
