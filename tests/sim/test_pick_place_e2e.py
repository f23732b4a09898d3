"""One simulated pick and place end to end at small resolution, through the CLI:
benchmark demo -> segmentation -> extraction -> warp onto a new live scene -> grasp -> IK -> MuJoCo."""

import json

import imageio.v2 as imageio
import numpy as np
import pytest

from ditto_core.cli import main
from ditto_core.documents import RunDocument
from ditto_core.sim.video import is_mp4

SEED = 1  # a live coke_tray scene that this pipeline solves at 320x240 (checked; see docs/robot.md)


@pytest.mark.slow
def test_coke_tray_end_to_end(tmp_path) -> None:
    out = tmp_path / "run"
    rc = main(
        [
            "sim",
            "run",
            "--task",
            "coke_tray",
            "--seed",
            str(SEED),
            "--resolution",
            "320x240",
            "--cache",
            str(tmp_path / "demo"),
            "-o",
            str(out),
            "-q",
        ]
    )
    assert rc == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["kind"] == "ditto.run/v1" and doc["task"] == "coke_tray"
    for phase in ("warp", "grasp", "motion", "task"):
        assert doc["phases"][phase]["ok"], (phase, doc["phases"][phase]["reason"])
    assert doc["success"] is True
    assert doc["metrics"]["real_time_factor"] > 1.0  # physics faster than real time
    assert doc["timings"]["plan"] < 5.0
    video = out / doc["video"]
    assert is_mp4(video)
    frames = [f for f in imageio.get_reader(video)]
    assert len(frames) > 20 and frames[0].shape[2] == 3
    _check_viewer_fields(RunDocument.model_validate(doc))


def _check_viewer_fields(run: RunDocument) -> None:
    """What the 3D viewer draws: the arm base, the executed joint path and the grasp candidates."""
    from ditto_core.robot.panda import FINGER_OPEN
    from ditto_core.sim.run import kinematics

    assert run.T_cam_base is not None
    T = np.asarray(run.T_cam_base)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    assert 0.3 < np.linalg.norm(T[:3, 3]) < 3.0  # the base is a plausible distance from the camera
    # Executed joint path: bounded, time-ordered, continuous, within the joint limits.
    path = run.joint_trajectory
    assert 20 < len(path) <= 200
    t = np.array([w.t for w in path])
    q = np.array([w.q for w in path])
    g = np.array([w.gripper for w in path])
    assert t[0] < 0.2 and np.all(np.diff(t) > 0)
    assert t[-1] == pytest.approx(run.metrics["sim_time_s"], abs=0.2)
    dq = np.abs(np.diff(q, axis=0)).max(axis=1) / np.diff(t)
    assert dq.max() < 2.6, dq.max()  # below the Panda's slowest joint speed limit (2.61 rad/s): no jumps
    kin = kinematics()
    assert np.all(q >= kin.lower[:7] - 0.02) and np.all(q <= kin.upper[:7] + 0.02)
    assert np.all((g >= -1e-3) & (g <= 2 * FINGER_OPEN + 1e-3))
    assert g[0] > 0.07 and g.min() < 0.07  # starts open, closes on the object
    # The hand ends its path where the grasp was planned: FK of the path passes near the chosen grasp.
    assert run.grasp is not None
    chosen = np.asarray(run.grasp["T_cam_ee"])
    T_base_ee = np.asarray(run.grasp["T_base_ee"])
    np.testing.assert_allclose(T @ T_base_ee, chosen, atol=1e-9)
    tcp = np.array([kin.fk(qi)[:3, 3] for qi in q])
    assert np.linalg.norm(tcp - T_base_ee[:3, 3], axis=1).min() < 0.01
    # Candidates: camera frame, the chosen grasp among them (up to the fingers' symmetric flip about z).
    cands = run.grasp_candidates
    assert 0 < len(cands) <= 21
    ranks = [c.rank for c in cands]
    assert ranks == sorted(ranks) and ranks[0] == 0
    pick = next(c for c in cands if c.rank == int(run.grasp["rank"]))
    Tc = np.asarray(pick.T_cam_ee)
    np.testing.assert_allclose(Tc[:3, 3], chosen[:3, 3], atol=1e-6)
    np.testing.assert_allclose(Tc[:3, 2], chosen[:3, 2], atol=1e-6)  # same approach axis
