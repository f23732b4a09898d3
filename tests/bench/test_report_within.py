"""Table I(a) aggregation: per-pair mean (no matches = 0 %), mean over matched pairs, pooled rate, N statistics."""

from __future__ import annotations

import pytest

from ditto_core.bench.report import summarize


def _row(matches: int, inliers: int, target_px: int) -> dict:
    rate = inliers / matches if matches else 0.0
    return dict(table="I_a", task="t", episode="e", method="dis", mode="full", frame_a=0, frame_b=1,
                matches=matches, inliers=inliers, rate=rate, seconds=0.1, target_px=target_px)  # fmt: skip


def test_table_I_a_readings() -> None:
    rows = [_row(2000, 2000, 5000), _row(100, 50, 60), _row(0, 0, 900), _row(1000, 1000, 1000)]
    v = summarize(rows, None)["table_I_a"]["full"]["dis"]
    assert v["rate"] == pytest.approx(100 * (1 + 0.5 + 0 + 1) / 4)
    assert v["rate_matched"] == pytest.approx(100 * (1 + 0.5 + 1) / 3)
    assert v["pairs_without_matches"] == 1
    assert v["rate_pooled"] == pytest.approx(100 * 3050 / 3100)
    assert v["inliers"] == pytest.approx(3050 / 4) and v["median_inliers"] == pytest.approx(525)
    assert v["pairs_1000"] == 2 and v["pairs_reach_1000"] == 2
