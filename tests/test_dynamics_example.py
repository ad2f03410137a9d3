"""examples/optimize_torque_rate.py runs end to end in its quick mode and meets the limit."""

from __future__ import annotations

from tests._examples import run_quick


def test_optimize_torque_rate_quick(tmp_path):
    doc = run_quick("optimize_torque_rate.py", tmp_path)
    limit = doc["rate_limit"]
    # the straight start violates the torque-rate limit; the optimised motion respects it
    # (peaks measured on a dense grid, finer than the one the loss sees)
    assert doc["before"]["rate_peak"] > limit
    assert doc["after"]["rate_peak"] < limit
    assert doc["after"]["rate_rms"] < doc["before"]["rate_rms"]
    assert doc["after"]["torque_peak_over_limit"] < 1.0
    assert doc["after"]["speed_peak_over_limit"] < 1.02  # a soft hinge: within 2 %
    for name in doc["plots"]:
        assert (tmp_path / name).stat().st_size > 1000
