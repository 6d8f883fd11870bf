"""The verdict rules of the report (experiments/analysis/report.py) on hand-made flatness figures."""

import pytest

from experiments.analysis import report


def _claim(monkeypatch, lmkf, baselines):
    """flat_claim with LMKF's max/min per curve ``lmkf`` and the same figure ``baselines`` for
    every paper baseline."""
    def fake(ds, est, curves):
        vals = lmkf if est == "lmkf" else baselines
        return [(f"c{i}", f, (50, 50)) for i, f in enumerate(vals)]
    monkeypatch.setattr(report, "flatness", fake)
    return report.flat_claim(None, None)["verdict"]


@pytest.mark.parametrize("lmkf, base, verdict", [
    ([1.1, 1.2], [2.0, 2.0], "confirmed"),            # flat, and flatter than every baseline
    ([1.1, 1.4], [1.05, 1.2], "partly"),              # flat, but the baselines are flatter
    ([1.6, 1.7, 1.8, 1.9, 2.0], [3.0] * 5, "partly"),  # flatter everywhere, not flat
    ([2.0, 3.0], [1.1, 1.2], "not confirmed"),         # neither
])
def test_flat_claim_verdicts(monkeypatch, lmkf, base, verdict):
    assert _claim(monkeypatch, lmkf, base) == verdict
