"""Scene specs of the ten tasks: sampling, determinism, MJCF compilation, files, geometry helpers."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ditto_core.errors import InvalidConfig
from ditto_core.scenes import (
    TASKS,
    PartSpec,
    apply_scene_state,
    dump_scene_file,
    load_scene_file,
    sample_scene,
    scene_to_mjcf,
)
from ditto_core.scenes._se3 import inv


def test_tasks_are_the_papers_ten() -> None:
    assert len(TASKS) == 10 and len(set(TASKS)) == 10
    assert {"coke_tray", "plug_charger", "drawer_open", "cabinet_open"} <= set(TASKS)


def test_unknown_task_lists_valid_names() -> None:
    with pytest.raises(InvalidConfig, match="valid tasks are coke_tray, sponge_tray"):
        sample_scene("juggling", 0)


@pytest.mark.parametrize("task", TASKS)
def test_scene_compiles_and_objects_rest_on_the_table(task: str) -> None:
    spec = sample_scene(task, 3)
    model = mujoco.MjModel.from_xml_string(scene_to_mjcf(spec, width=320, height=240))
    data = mujoco.MjData(model)
    apply_scene_state(model, data, spec)
    for obj in spec.objects:
        if obj.role == "static":
            continue
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, obj.name)
        assert bid >= 0
        np.testing.assert_allclose(data.xpos[bid], obj.T_world_body[:3, 3], atol=1e-9)
        if obj.articulation is not None:
            continue  # hangs in its carcass
        # the lowest surface point touches the table top (z = 0) within 2 mm
        pts = obj.surface_points(4000, np.random.default_rng(0))
        z = (pts @ obj.T_world_body[:3, :3].T + obj.T_world_body[:3, 3])[:, 2]
        assert abs(z.min()) < 0.002, f"{obj.name} lowest point at z={z.min():.4f}"
    assert spec.manipulated.role == "manipulated"


@pytest.mark.parametrize("task", ["coke_tray", "cabinet_open"])
def test_sampling_is_deterministic_and_varies_with_seed(task: str) -> None:
    a, b, c = sample_scene(task, 1), sample_scene(task, 1), sample_scene(task, 2)
    assert a == b
    assert a.manipulated.pos != c.manipulated.pos


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_scene_file_round_trip(tmp_path, suffix: str) -> None:
    spec = sample_scene("drawer_open", 4)
    p = dump_scene_file(spec, tmp_path / f"scene{suffix}")
    assert load_scene_file(p) == spec


def test_bad_scene_file_message(tmp_path) -> None:
    p = tmp_path / "scene.json"
    p.write_text("[1, 2]")
    with pytest.raises(InvalidConfig, match="must hold a mapping"):
        load_scene_file(p)
    with pytest.raises(InvalidConfig, match="does not exist"):
        load_scene_file(tmp_path / "nope.json")


def test_part_validation() -> None:
    with pytest.raises(InvalidConfig, match="valid shapes are"):
        PartSpec("torus", (0.1,))  # type: ignore[arg-type]
    with pytest.raises(InvalidConfig, match="needs 3 positive size values"):
        PartSpec("box", (0.1, 0.1))


def test_surface_points_lie_on_the_surface() -> None:
    obj = sample_scene("hanoi_ring", 0).manipulated  # a composite of capsules
    pts = obj.surface_points(2000, np.random.default_rng(0))
    assert obj.surface_distance(pts).max() < 1e-9


def test_hinge_articulation_rotates_about_its_anchor() -> None:
    door = sample_scene("cabinet_open", 0).manipulated
    art = door.articulation
    assert art is not None and art.kind == "hinge"
    M = art.T_body0_body(0.7)
    anchor = np.append(art.anchor, 1.0)
    np.testing.assert_allclose(M @ anchor, anchor, atol=1e-12)  # the hinge line stays put
    np.testing.assert_allclose(np.arccos((np.trace(M[:3, :3]) - 1) / 2), 0.7, atol=1e-9)
    # the free edge (handle side, +x) swings towards the camera (-y in the body frame)
    edge = M @ np.array([-art.anchor[0], 0, 0, 1.0])
    assert edge[1] < -0.05


def test_camera_pose_matches_mujoco() -> None:
    spec = sample_scene("coke_tray", 0)
    model = mujoco.MjModel.from_xml_string(scene_to_mjcf(spec, width=320, height=240))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, spec.camera.name)
    R = data.cam_xmat[cid].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    T = spec.camera.T_world_cam()
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-6)
    # the look-at point projects onto the optical axis
    p = inv(T) @ np.append(spec.camera.lookat, 1.0)
    np.testing.assert_allclose(p[:2], 0.0, atol=1e-9)
