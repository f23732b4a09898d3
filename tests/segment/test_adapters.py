"""SAM / Hands23 adapters: local weights only, clear errors when not configured; exported names resolve."""

from __future__ import annotations

import importlib

import pytest

from ditto_core.errors import MissingWeights
from ditto_core.segment.hands23 import HANDS23_ENV, Hands23Segmenter
from ditto_core.segment.sam import SAM_ENV, SamSegmenter


def test_sam_without_weights_names_the_variable(monkeypatch) -> None:
    monkeypatch.delenv(SAM_ENV, raising=False)
    with pytest.raises(MissingWeights, match="set DITTO_SAM_WEIGHTS=.*never downloads"):
        SamSegmenter()
    monkeypatch.setenv(SAM_ENV, "/nonexistent/sam.pth")
    with pytest.raises(MissingWeights, match="'/nonexistent/sam.pth' \\(from DITTO_SAM_WEIGHTS\\) does not exist"):
        SamSegmenter()


def test_sam_with_weights_but_no_package(monkeypatch, tmp_path) -> None:
    pytest.importorskip("torch")
    if importlib.util.find_spec("segment_anything") is not None:
        pytest.skip("segment-anything is installed here")
    w = tmp_path / "sam.pth"
    w.write_bytes(b"x")
    monkeypatch.setenv(SAM_ENV, str(w))
    with pytest.raises(MissingWeights, match="pip install segment-anything"):
        SamSegmenter()


def test_hands23_without_weights_or_config(monkeypatch, tmp_path) -> None:
    monkeypatch.delenv(HANDS23_ENV, raising=False)
    with pytest.raises(MissingWeights, match="set DITTO_HANDS23_WEIGHTS="):
        Hands23Segmenter()
    w = tmp_path / "model_final.pth"
    w.write_bytes(b"x")
    monkeypatch.setenv(HANDS23_ENV, str(w))
    monkeypatch.delenv("DITTO_HANDS23_CONFIG", raising=False)
    with pytest.raises(MissingWeights, match="DITTO_HANDS23_CONFIG"):
        Hands23Segmenter()


@pytest.mark.parametrize(
    "name",
    [
        "ditto_core.segment",
        "ditto_core.segment.propagate",
        "ditto_core.segment.colors",
        "ditto_core.segment.frame_arrays",
        "ditto_core.segment.track",
        "ditto_core.segment.video_pass",
        "ditto_core.segment.tabletop",
        "ditto_core.segment.sources",
    ],
)
def test_exported_names_resolve(name: str) -> None:
    mod = importlib.import_module(name)
    for attr in mod.__all__:
        assert hasattr(mod, attr), f"{name}.__all__ lists {attr!r}"
