"""Property-based run of every operation in the OpenAPI schema: no input may produce a 5xx."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402

from server.main import create_app  # noqa: E402
from server.settings import Settings  # noqa: E402

_DATA = Path(tempfile.mkdtemp(prefix="ditto-schemathesis-"))
# One worker process at most, and no sample demo: the run exercises the API, not the pipeline.
app = create_app(Settings(data_dir=_DATA / "data", sample_demo=False, viewer=False, workers=1, blob_fsync=False))
schema = schemathesis.openapi.from_asgi("/openapi.json", app)


@pytest.fixture(scope="module", autouse=True)
def _stop_workers():
    yield
    app.state.ditto.backend.shutdown()


@pytest.mark.slow
@schema.parametrize()
@settings(max_examples=5, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_no_server_errors(case: schemathesis.Case) -> None:
    case.call_and_validate(checks=[not_a_server_error])
