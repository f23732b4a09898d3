from pathlib import Path

import pytest

from ditto_core.errors import MissingWeights
from ditto_core.weights import resolve_weight_file

ENV = "DITTO_TEST_MODEL_WEIGHTS"


def test_explicit_path_wins_over_the_variable(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    a, b = tmp_path / "a.pth", tmp_path / "b.pth"
    a.write_bytes(b"a")
    b.write_bytes(b"b")
    monkeypatch.setenv(ENV, str(b))
    assert resolve_weight_file(a, env=ENV, what="M", hint="h") == a
    assert resolve_weight_file(None, env=ENV, what="M", hint="h") == b


def test_unset_or_blank_variable_names_the_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    for value in (None, "   "):
        if value is None:
            monkeypatch.delenv(ENV, raising=False)
        else:
            monkeypatch.setenv(ENV, value)
        with pytest.raises(MissingWeights, match="M needs a local weight file and none is configured: set X.*never"):
            resolve_weight_file(None, env=ENV, what="M", hint="set X")


def test_missing_file_and_directory_say_where_the_path_came_from(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv(ENV, str(tmp_path / "gone.pth"))
    with pytest.raises(MissingWeights, match=f"gone.pth' \\(from {ENV}\\) does not exist"):
        resolve_weight_file(None, env=ENV, what="M", hint="h")
    with pytest.raises(MissingWeights, match="\\(given\\) does not exist or is not a file"):
        resolve_weight_file(tmp_path, env=ENV, what="M", hint="h")


def test_home_is_expanded(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    (tmp_path / "w.pth").write_bytes(b"w")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert resolve_weight_file("~/w.pth", env=ENV, what="M", hint="h") == tmp_path / "w.pth"
