"""The comparison with the paper finds exactly the known set of discrepancies.

A change in the derivation or the transcription that adds or removes a
discrepancy fails here: the list below is the record of what the paper gets
wrong, and each entry carries its argument and numeric effect in the report."""

from __future__ import annotations

import json

import pytest

from .conftest import GENERATED

EXPECTED_DISCREPANCIES = {
    # equations
    "eq12",           # spurious K phidot (xdot cos + ydot sin) in the yaw equation
    "eq18.C[3]",      # the same term in C of the slip model
    "eq18.F[3]",      # +d (F_LaR + F_LaL): wrong sign of the lateral-traction moment
    "eq25.LaR",       # lateral friction along the slip velocity (must oppose it)
    "eq25.LaL",
    "eq26.diff",      # load transfer to the inner wheel
    "eq27",           # dimensionally inconsistent closed form
    "eq28", "eq29",   # follow (26)
    "ns.C[3]",        # the spurious term again in the no-slip C
    "ns.unknowns",    # multipliers labelled F_LaR, F_LaL instead of F_LoR, F_LoL
    "limit.vehicle",  # whole-vehicle friction test is necessary, not sufficient
    # data and text
    "data.C_is_COM", "data.castor_load", "text.eq32_reused", "text.switch_condition",
}


def test_discrepancy_set(paper):
    assert set(paper.check.discrepancies) == EXPECTED_DISCREPANCIES


def test_every_agreement_counted(paper):
    entries = paper.check.entries
    assert len(entries) == 2 * (64 + 8 + 16 + 8) + 36  # matrices of (18) and no-slip, plus 36 others
    assert sum(e.agrees for e in entries) == len(entries) - 12


def test_disagreements_carry_argument_and_effect(paper):
    for e in paper.check.entries:
        if not e.agrees:
            assert e.argument and "NO ARGUMENT" not in e.argument, e.id
            assert e.effect, e.id
            assert e.paper and e.derived


def test_numbers_in_the_report(paper):
    by_id = {f.id: f for f in paper.check.findings}
    assert "K = -0.332 kg m" in by_id["data.C_is_COM"].detail
    assert "8.79 mm ahead of C" in by_id["data.C_is_COM"].detail
    effects = {e.id: e.effect for e in paper.check.entries}
    # K phidot v_lon at phidot = -0.8 rad/s, v_lon = 1 m/s: -0.332 * -0.8 = 0.2656 N m
    assert "0.2656 N m" in effects["eq12"]
    assert "energy injected" in effects["eq25.LaR"]


def test_lateral_friction_sign_matters_physically(paper):
    """The paper's (25) makes lateral friction do positive work at the reference state."""
    e = next(e for e in paper.check.entries if e.id == "eq25.LaR")
    paper_power = float(e.effect.split("paper ")[1].split(" W")[0])
    assert paper_power > 0


def test_committed_report_matches(paper):
    data = json.loads((GENERATED / "paper" / "paper_check.json").read_text())
    assert set(data["discrepancies"]) == EXPECTED_DISCREPANCIES
    text = (GENERATED / "paper" / "paper_check.md").read_text()
    for key in EXPECTED_DISCREPANCIES:
        assert f"`{key}`" in text


@pytest.mark.parametrize("tag", ["eq10", "eq11", "eq13", "eq14", "eq9", "eq15", "eq16", "eq17", "eq31", "eq32",
                                 "eq33", "eq26.sum", "eq25.LoR", "eq25.LoL"])
def test_known_agreements(paper, tag):
    assert next(e for e in paper.check.entries if e.id == tag).agrees
