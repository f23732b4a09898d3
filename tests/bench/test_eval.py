"""The evaluation: tables from a tiny benchmark, plumbing checked against ground truth, no-GT datasets."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from ditto_core.bench.eval import EvalConfig, _between, _load, _pose_err, evaluate, merge_results
from ditto_core.cli import main
from ditto_core.correspondence import get_method
from ditto_core.errors import InvalidConfig
from ditto_core.trajectory import ExtractConfig, extract_trajectory

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tiny_results(tiny_bench: Path, tmp_path_factory) -> Path:
    cfg = EvalConfig(
        within_methods=("dis",), between_methods=("dis", "sift"), within_modes=("full", "pipeline"), pairs_per_demo=4
    )
    return evaluate(tiny_bench, tmp_path_factory.mktemp("res"), cfg, show_bar=False)


def test_evaluate_tiny_benchmark(tiny_results: Path) -> None:
    out = tiny_results
    for name in ("results.json", "results.md", "table_I_a_rate.png", "table_II_rot.png", "gt_warp_trans_end.png"):
        assert (out / name).is_file(), name
    res = json.loads((out / "results.json").read_text())
    s = res["summary"]
    ia = s["table_I_a"]["full"]["dis"]
    assert ia["pairs"] == 8 and 50 < ia["rate"] <= 100 and ia["inliers"] > 50
    assert set(s["table_I_a"]) == {"full", "pipeline"}
    rows_ib = [r for r in res["rows"] if r["table"] == "I_b"]
    assert len(rows_ib) == 2 * 2 * 2  # ordered pairs x methods x (object, secondary)
    assert {r["kind"] for r in rows_ib} == {"object", "secondary"}
    assert s["table_II"]["dis"]["sift"]["pairs"] == 2
    ge = s["gt_extraction"]["dis"]["coke_tray"]
    # the first steps (lifting, small motions) are tracked well: the median per-step error is small
    assert ge["rot_step_median"] < 0.05 and ge["trans_step_median"] < 0.01
    md = (out / "results.md").read_text()
    assert "Table I(a)" in md and "Table II" in md and "RAFT: 88.2" in md


def test_self_warp_end_error_equals_chained_extraction_error(tiny_bench: Path) -> None:
    """Warping a demo onto its own start image must give identity transforms, zero start error, and an end
    error equal to the chained extraction error (the plumbing of frames and conventions is consistent)."""
    cfg = EvalConfig(within_methods=("dis",), between_methods=("dis",))
    ep = _load(tiny_bench / "coke_tray" / "demo_0", "coke_tray", cfg)
    traj = extract_trajectory(ep.rec, ExtractConfig(on_failure="identity"))
    P = traj.poses()
    rows = _between(ep, ep, {"dis": get_method("dis")}, {(ep.name, "dis"): P}, cfg)
    ib = [r for r in rows if r["table"] == "I_b"]
    assert all(r["rate"] > 0.99 and r["rot_err"] < 1e-6 and r["trans_err"] < 1e-6 for r in ib)
    gw = next(r for r in rows if r["table"] == "gt_warp")
    assert gw["rot_start"] < 1e-6 and gw["trans_start"] < 1e-6
    assert ep.gt is not None
    M_est = P[-1] @ np.linalg.inv(P[0])
    M_true = ep.gt.motion(traj.frames[0], traj.frames[-1])
    r, _ = _pose_err(M_est, M_true)
    assert gw["rot_end"] == pytest.approx(r, abs=1e-6)


def test_pose_err_measures_at_the_point() -> None:
    T = np.eye(4)
    T[:3, 3] = [0.01, 0, 0]
    assert _pose_err(T, np.eye(4)) == pytest.approx((0.0, 0.01))
    R = np.eye(4)
    R[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    r, t = _pose_err(R, np.eye(4), np.zeros(3))
    assert r == pytest.approx(np.pi / 2) and t == pytest.approx(0.0)


def test_dataset_without_ground_truth(tiny_bench: Path, tmp_path: Path) -> None:
    """The real DITTO layout has no gt/: only the pseudo-GT tables, with the recording's own masks."""
    for k in (0, 1):
        src = tiny_bench / "coke_tray" / f"demo_{k}"
        dst = tmp_path / "data" / "coke_tray" / f"ep{k}"
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns("gt"))
        shutil.copytree(src / "gt" / "masks", dst / "masks")
    cfg = EvalConfig(within_methods=("dis",), between_methods=("sift",), within_modes=("full",), pairs_per_demo=2)
    out = evaluate(tmp_path / "data", tmp_path / "res", cfg, show_bar=False)
    s = json.loads((out / "results.json").read_text())["summary"]
    assert s["table_I_a"]["full"]["dis"]["pairs"] == 4
    assert s["table_II"]["dis"]["sift"]["pairs"] == 2
    assert s["gt_extraction"] == {} and s["gt_warp"] == {}


def test_eval_errors(tmp_path: Path, capsys) -> None:
    with pytest.raises(InvalidConfig, match="valid options are"):
        EvalConfig(within_methods=("nope",))
    assert main(["bench", "eval", str(tmp_path / "missing"), "-o", str(tmp_path / "r")]) == 2
    assert "is not a directory" in capsys.readouterr().err


def test_merge_results(tiny_results: Path, tmp_path: Path) -> None:
    out = merge_results([tiny_results, tiny_results], tmp_path / "merged")
    s = json.loads((out / "results.json").read_text())["summary"]
    assert s["table_I_a"]["full"]["dis"]["pairs"] == 16  # twice the single run's 8
    other = tmp_path / "other"
    other.mkdir()
    doc = json.loads((tiny_results / "results.json").read_text())
    doc["meta"]["config"]["frames"] = 7
    (other / "results.json").write_text(json.dumps(doc))
    with pytest.raises(InvalidConfig, match="different configurations"):
        merge_results([tiny_results, other], tmp_path / "bad")


def test_within_only_runs_table_I_a_alone(tiny_bench: Path, tmp_path: Path) -> None:
    cfg = EvalConfig(within_methods=("dis",), between_methods=("dis",), pairs_per_demo=2, within_only=True)
    out = evaluate(tiny_bench, tmp_path / "res", cfg, show_bar=False)
    res = json.loads((out / "results.json").read_text())
    assert {r["table"] for r in res["rows"]} == {"I_a"}
    assert all(r["target_px"] > 0 for r in res["rows"])
    assert res["summary"]["table_I_a"]["full"]["dis"]["pairs"] == 4
    assert "pooled rate" in (out / "results.md").read_text()
