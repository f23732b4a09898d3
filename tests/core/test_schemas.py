"""docs/schemas/*.schema.json are the current JSON Schemas of the TRAJ and WARPED documents."""

from __future__ import annotations

from pathlib import Path

from ditto_core.cli_pipeline import document_schemas

DOCS = Path(__file__).resolve().parents[2] / "docs" / "schemas"


def test_committed_schemas_are_current() -> None:
    for name, text in document_schemas().items():
        path = DOCS / name
        assert path.is_file(), f"{path} missing: run export_schemas() (see docs/core.md)"
        assert path.read_text() == text, f"{path} is stale: run export_schemas() (see docs/core.md)"
