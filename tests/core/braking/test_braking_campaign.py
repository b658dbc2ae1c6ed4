"""The braking property campaign in CI size (issue 14; ``tests/braking_campaign.py`` runs the
large version outside CI and says what each case is)."""

from __future__ import annotations

import braking_campaign


def test_random_sheets_and_approaches_never_violate_nor_leave_the_band() -> None:
    results = braking_campaign.campaign(6, first_seed=1400)
    assert {r.kind for r in results} == {"straight-in", "sprint"}
    for r in results:
        assert r.violations == 0, r
        assert r.band_excess <= 1e-9, r
        assert r.undershoot <= 1e-9, r  # at rest wherever the band is 0: no undershoot
        assert r.clipped == 0, r
        assert r.pinned == 0, r
