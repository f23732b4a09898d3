"""The extraction timing command (ditto_core.bench.extract_timing) on the tiny rendered benchmark: it runs, its
numbers are consistent (not their size), and an A/B against this very checkout gives identical trajectories."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from ditto_core.bench.baseline import Checkout
from ditto_core.bench.extract_timing import (
    EXTRACTION_MODULES,
    STAGES,
    Variant,
    _episodes,
    main,
    parse_demos,
    summarise,
    time_extractions,
)

ROOT = Path(__file__).resolve().parents[2]


def test_demo_lists() -> None:
    assert parse_demos("0-4") == [0, 1, 2, 3, 4]
    assert parse_demos("3,0-1, 1") == [0, 1, 3]
    with pytest.raises(ValueError, match="demo list"):
        parse_demos("0..4")


def test_checkout_modules_are_apart_outside_active() -> None:
    import ditto_core.tracking
    import ditto_core.trajectory

    own = {n: m for n, m in sys.modules.items() if n.startswith("ditto_core")}
    ck = Checkout(ROOT, EXTRACTION_MODULES)
    base = ck.import_module("ditto_core.trajectory")
    assert base is not ditto_core.trajectory and base.extract_trajectory is not ditto_core.trajectory.extract_trajectory
    assert {n: m for n, m in sys.modules.items() if n.startswith("ditto_core") and n in own} == own
    assert ditto_core.tracking is sys.modules["ditto_core.tracking"]  # the package attribute is restored too
    with ck.active():  # lazy imports inside resolve to the checkout's modules
        import ditto_core.tracking as inside

        assert inside is not own["ditto_core.tracking"] and sys.modules["ditto_core.trajectory"] is base
    assert sys.modules["ditto_core.tracking"] is own["ditto_core.tracking"]
    with pytest.raises(FileNotFoundError, match="checkout"):
        Checkout(ROOT / "docs", EXTRACTION_MODULES)


def test_timing_rows_summary_and_self_ab(tiny_bench: Path, tmp_path: Path, capsys) -> None:
    episodes = _episodes(tiny_bench, None, [0])
    assert [(t, ep.name) for t, ep in episodes] == [("coke_tray", "demo_0")]
    rows = time_extractions(episodes, [Variant.baseline(ROOT), Variant.current()], repeats=2, show_bar=False)
    (d,) = rows
    for v in ("baseline", "current"):
        assert len(d.wall_s[v]) == len(d.cpu_s[v]) == 2 and min(d.wall_s[v]) > 0 and min(d.cpu_s[v]) > 0
        for k in range(2):  # the stages are parts of the call's wall time (retrack: a part of the others)
            staged = sum(d.stages[v][s][k] for s in STAGES if s != "retrack")
            assert 0 < staged <= d.wall_s[v][k] and d.stages[v]["retrack"][k] <= staged
        assert set(d.accuracy[v]) >= {"meets_step", "meets_chain", "step_rot_max"}
    assert d.accuracy["baseline"] == d.accuracy["current"]
    assert d.difference == [0.0, 0.0]  # the same code, seeded: the same trajectory
    s = summarise(rows)
    cur = s["variants"]["current"]
    assert cur["tasks"]["coke_tray"]["cpu_s"] == pytest.approx(np.median(d.cpu_s["current"]))
    assert cur["max_demo"] == "coke_tray demo_0" and s["target_changes"] == []
    out = tmp_path / "t.json"
    assert main([str(tiny_bench), "--demos", "0-1", "--repeats", "1", "--no-bar", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["summary"]["demos"] == 2 and [r["episode"][-6:] for r in doc["demos"]] == ["demo_0", "demo_1"]
    text = capsys.readouterr().out
    assert "| coke_tray | current |" in text and "current: CPU median" in text
