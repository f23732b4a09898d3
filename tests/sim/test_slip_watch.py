"""The slip watch during the follow: what a real hand senses (its width, its contacts) tells a drop."""

from types import SimpleNamespace

import pytest

from ditto_core.sim import execute
from ditto_core.sim.execute import ExecConfig, _SlipWatch


class _FakeSim:
    def __init__(self) -> None:
        self.gap = 0.02

    def finger(self) -> float:
        return self.gap


def _watch(monkeypatch: pytest.MonkeyPatch, touching: list[bool]) -> tuple[_SlipWatch, _FakeSim, SimpleNamespace]:
    monkeypatch.setattr(execute, "_hand_touches", lambda m, d, b: touching[0])
    sim, data = _FakeSim(), SimpleNamespace(time=10.0)
    return _SlipWatch(sim, None, data, {1}, 0.02, ExecConfig()), sim, data  # type: ignore[arg-type]


def test_a_held_object_is_not_lost(monkeypatch: pytest.MonkeyPatch) -> None:
    w, sim, data = _watch(monkeypatch, [True])
    for k in range(100):
        data.time = 10.0 + 0.01 * k
        sim.gap = 0.02 - 0.002 * k / 100  # the grip settles 2 mm per finger: below the 3 mm closure sign
        w()
    assert w.lost_at is None


def test_fingers_closing_further_mean_the_object_slipped(monkeypatch: pytest.MonkeyPatch) -> None:
    w, sim, data = _watch(monkeypatch, [True])
    data.time, sim.gap = 10.5, 0.016
    w()
    assert w.lost_at == pytest.approx(0.5)
    assert "closed 8 mm further" in w.why


def test_contact_lost_for_longer_than_slip_time(monkeypatch: pytest.MonkeyPatch) -> None:
    touching = [True]
    w, sim, data = _watch(monkeypatch, touching)
    touching[0] = False
    for k in range(10):  # 0.09 s off: a bounce, not a drop
        data.time = 11.0 + 0.01 * k
        w()
    assert w.lost_at is None
    touching[0] = True
    data.time = 11.1
    w()
    touching[0] = False
    for k in range(30):
        data.time = 12.0 + 0.01 * k
        w()
    assert w.lost_at == pytest.approx(2.0)
    assert w.why == "contact lost"
