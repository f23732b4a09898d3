"""The warp timing command (ditto_core.bench.warp_timing): its summary and JSON shape, the baseline loader and
the frozen table planes, on tiny inputs (no rendering)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import ditto_core.bench.warp_timing as wt
from ditto_core.bench.warp_timing import ViewTiming, load_baseline, summarise

ROOT = Path(__file__).resolve().parents[2]


def _view(task: str, k: int, a: list[float], b: list[float], *, ok_b: bool = True, shift: float = 0.0) -> ViewTiming:
    T = np.eye(4)
    T2 = np.eye(4)
    T2[0, 3] = shift
    return ViewTiming(
        task, k, {"baseline": a, "current": b}, {"baseline": True, "current": ok_b}, {"baseline": "", "current": ""},
        {"baseline": {"object": "registration"}, "current": {"object": "registration"}},
        {"baseline": T.tolist(), "current": T2.tolist()}, {"baseline": None, "current": None},
    )  # fmt: skip


def test_summary_medians_max_and_differences() -> None:
    views = [
        _view("coke_tray", 0, [0.5, 0.7, 0.6], [0.4, 0.5, 0.45]),
        _view("coke_tray", 1, [1.2, 1.0, 1.1], [0.9, 0.8, 1.0], shift=0.0001),
        _view("hanoi_ring", 0, [0.3, 0.3, 0.3], [0.2, 0.25, 0.3], ok_b=False),
    ]
    s = summarise(views)
    base, cur = s["variants"]["baseline"], s["variants"]["current"]
    assert base["median_cpu_s"] == pytest.approx(0.6) and base["max_cpu_s"] == pytest.approx(1.1)
    assert cur["median_cpu_s"] == pytest.approx(0.45) and cur["max_cpu_s"] == pytest.approx(0.9)
    assert base["max_view"] == "coke_tray 1" and cur["ok"] == 2 and base["ok"] == 3
    # the first timed call of each task's first view
    assert base["first_call_per_demo_max_cpu_s"] == pytest.approx(0.5)
    assert s["max_object_difference"] == [pytest.approx(0.0001), 0.0]
    assert s["max_secondary_difference"] == [0.0, 0.0]
    assert s["judgement_changes"] == ["hanoi_ring 0"] and len(s["load_average"]) == 3


def test_command_writes_rows_and_summary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    views = [_view("sponge_tray", 0, [0.5], [0.4]), _view("sponge_tray", 1, [0.9], [0.7])]
    seen = {}

    def fake(demos, tasks, scenes, repeats, **kw):  # type: ignore[no-untyped-def]
        seen.update(demos=demos, tasks=tasks, scenes=scenes, repeats=repeats)
        return views

    monkeypatch.setattr(wt, "time_warps", fake)
    out = tmp_path / "t.json"
    assert wt.main(["--demos", str(tmp_path), "--tasks", "sponge_tray", "--scenes", "2", "--repeats", "1",
                    "--json", str(out)]) == 0  # fmt: skip
    assert seen == {"demos": tmp_path, "tasks": ["sponge_tray"], "scenes": 2, "repeats": 1}
    doc = json.loads(out.read_text())
    assert set(doc) == {"summary", "views"} and len(doc["views"]) == 2
    assert doc["views"][1]["cpu_s"]["current"] == [0.7] and doc["views"][0]["task"] == "sponge_tray"
    assert doc["summary"]["variants"]["current"]["max_cpu_s"] == pytest.approx(0.7)
    assert "current: median" in capsys.readouterr().out


def test_baseline_is_loaded_beside_this_tree() -> None:
    import ditto_core.registration
    import ditto_core.warp

    before = {n: sys.modules[n] for n in ("ditto_core.warp", "ditto_core.registration")}
    base = load_baseline(ROOT)
    assert base is not ditto_core.warp and base.warp_trajectory is not ditto_core.warp.warp_trajectory
    assert base.register_on_table is not ditto_core.registration.register_on_table
    assert {n: sys.modules[n] for n in before} == before  # this tree's modules are back in place
    with pytest.raises(FileNotFoundError, match="checkout"):
        load_baseline(ROOT / "docs")
