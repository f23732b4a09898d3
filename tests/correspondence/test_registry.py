"""Spec parsing, the method registry and its error messages."""

from __future__ import annotations

import pytest

from ditto_core.correspondence import METHOD_NAMES, all_specs, get_method, method_options, parse_spec
from ditto_core.correspondence.dis_flow import DisFlow
from ditto_core.correspondence.sift import SiftMatcher
from ditto_core.errors import InvalidConfig


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("dis", ("dis", False)),
        ("xfeat+detect", ("xfeat", True)),
        (" SIFT ", ("sift", False)),
        ("aliked-lightglue+detect", ("aliked-lightglue", True)),
        ("xfeat-lighterglue", ("xfeat-lighterglue", False)),
    ],
)
def test_parse_spec(spec: str, expected: tuple[str, bool]) -> None:
    assert parse_spec(spec) == expected


@pytest.mark.parametrize("spec", ["raftt", "dis+detection", "", "+detect", "loftr+detect+detect"])
def test_parse_spec_rejects_unknown_names_listing_valid_ones(spec: str) -> None:
    with pytest.raises(InvalidConfig) as info:
        parse_spec(spec)
    message = str(info.value)
    assert "valid options are dis, xfeat, xfeat-lighterglue, sift, aliked-lightglue, raft, loftr" in message
    assert repr(spec) in message


def test_every_name_has_a_detect_variant() -> None:
    specs = all_specs()
    assert len(specs) == 2 * len(METHOD_NAMES) == 14
    assert {parse_spec(s) for s in specs} == {(n, d) for n in METHOD_NAMES for d in (False, True)}


def test_get_method_passes_options() -> None:
    m = get_method("dis", fb_threshold=2.0, stride=2)
    assert isinstance(m, DisFlow) and m.config.fb_threshold == 2.0 and m.config.stride == 2 and m.name == "dis"
    assert isinstance(get_method("sift", ratio=0.7), SiftMatcher)


def test_get_method_rejects_unknown_options() -> None:
    with pytest.raises(InvalidConfig, match="unknown option.*'dis'; valid options are preset, fb_threshold"):
        get_method("dis", fb_treshold=2.0)
    with pytest.raises(InvalidConfig, match="fb_threshold must be > 0"):
        get_method("dis", fb_threshold=-1.0)


def test_method_options() -> None:
    assert method_options("dis") == (
        "preset", "fb_threshold", "stride", "max_points", "seed", "color_threshold", "color_edge_raw", "erode_px",
        "erode_min_keep", "coarse_init", "coarse_context", "coarse_search", "coarse_scale", "coarse_min_shift",
        "coarse_min_gain", "coarse_crop", "coarse_above",
    )  # fmt: skip


def test_timing_script_runs(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    from ditto_core.correspondence.timing import main

    monkeypatch.delenv("DITTO_RAFT_WEIGHTS", raising=False)
    assert main(["--methods", "dis", "raft", "--runs", "1", "--size", "160x120"]) == 0
    out = capsys.readouterr().out
    assert "| dis |" in out and "| raft | - | - | - | - | - | skipped: RAFT needs a local weight file" in out
    row = next(line for line in out.splitlines() if line.startswith("| dis |"))
    header = next(line for line in out.splitlines() if line.startswith("| method |"))
    assert row.count("|") == header.count("|")


@pytest.mark.parametrize(
    "module",
    ["base", "registry", "dis_flow", "sift", "xfeat", "lightglue", "raft", "raft_model", "loftr", "detect", "timing"],
)
def test_module_exports_resolve(module: str) -> None:
    import importlib

    mod = importlib.import_module(f"ditto_core.correspondence.{module}")
    for name in mod.__all__:
        assert hasattr(mod, name), f"{module}.__all__ lists {name!r} which does not exist"
    package = importlib.import_module("ditto_core.correspondence")
    assert all(hasattr(package, name) for name in package.__all__)
