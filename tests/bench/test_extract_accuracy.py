"""ditto_core.bench.extract_accuracy: the per-episode extraction error report against the ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ditto_core.bench.extract_accuracy import extract_accuracy, main
from ditto_core.bench.make import episode_dirs


def test_errors_are_consistent_and_the_cli_writes_them(tiny_bench: Path, tmp_path: Path, capsys) -> None:
    ep = episode_dirs(tiny_bench)["coke_tray"][0]
    a = extract_accuracy(ep)
    assert len(a.step_rot) == len(a.step_mm) == 10
    assert np.isclose(a.step_rot_max, max(a.step_rot), atol=1e-5) and np.isclose(
        a.step_mm_max, max(a.step_mm), atol=1e-3
    )
    # the chained error after the first step is that step's error: the largest chained error is at least it
    assert a.chain_rot_max >= a.step_rot[0] - 1e-9 and a.chain_mm_max >= a.step_mm[0] - 1e-3
    # a 320x240 demo: positions within the targets, rotations bounded (docs/core.md table)
    assert a.step_mm_max < 2.0 and a.chain_mm_max < 5.0 and a.chain_rot_max < 0.2
    out = tmp_path / "acc.json"
    assert main([str(ep), "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert rows[0]["step_rot"] == a.step_rot  # deterministic (seeded RANSAC and subsets)
    assert "| episode |" in capsys.readouterr().out
