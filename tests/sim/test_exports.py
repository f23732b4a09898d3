"""Every name exported by the robot and sim packages resolves."""

import importlib

import pytest

MODULES = [
    "ditto_core.robot",
    "ditto_core.robot.panda",
    "ditto_core.robot.ik",
    "ditto_core.robot.grasp",
    "ditto_core.robot.cloud",
    "ditto_core.robot.plan",
    "ditto_core.sim",
    "ditto_core.sim.scene",
    "ditto_core.sim.live",
    "ditto_core.sim.run",
    "ditto_core.sim.execute",
    "ditto_core.sim.perceive",
    "ditto_core.sim.regrasp",
    "ditto_core.sim.success",
    "ditto_core.sim.video",
    "ditto_core.sim.bench",
    "ditto_core.sim.demo",
    "ditto_core.sim.episode",
    "ditto_core.sim.evaluate",
    "ditto_core.sim.render",
]


@pytest.mark.parametrize("name", MODULES)
def test_exports_resolve(name: str) -> None:
    mod = importlib.import_module(name)
    assert mod.__all__, f"{name} exports nothing"
    for attr in mod.__all__:
        assert hasattr(mod, attr), f"{name}.__all__ lists {attr!r} which does not exist"


def test_cli_registers_sim_run_and_bench_sim() -> None:
    from ditto_core.cli import build_parser

    p = build_parser()
    a = p.parse_args(["sim", "run", "--task", "coke_tray", "-o", "x"])
    assert a.func.__module__ == "ditto_core.sim.cli"
    b = p.parse_args(["bench", "sim", "--tasks", "all", "--episodes", "2"])
    assert b.func.__module__ == "ditto_core.sim.bench" and b.episodes == 2
