"""The ASGI shortcut for ``GET /demos/{id}`` and thumbnails answers exactly as the FastAPI routes do."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from server_testlib import Episodes, upload

from server.api.hotpath import HotPathMiddleware
from server.main import create_app
from server.settings import Settings

HEADERS = ("content-type", "content-length", "etag", "cache-control", "access-control-allow-origin")


@pytest.fixture
def served(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """Paths the shortcut answered itself (the rest went on to FastAPI)."""
    paths: list[str] = []
    original = HotPathMiddleware._answer

    def spy(self: HotPathMiddleware, scope: dict) -> object:
        answer = original(self, scope)
        if answer is not None:
            paths.append(scope["path"])
        return answer

    monkeypatch.setattr(HotPathMiddleware, "_answer", spy)
    yield paths


def _answers(settings: Settings, requests: list[tuple[str, dict[str, str]]]) -> list[tuple[int, bytes, dict]]:
    with TestClient(create_app(settings)) as c:
        out = []
        for url, headers in requests:
            r = c.get(url, headers=headers)
            out.append((r.status_code, r.content, {h: r.headers.get(h) for h in HEADERS}))
        return out


def test_the_shortcut_answers_like_the_routes(settings: Settings, episodes: Episodes, served: list[str]) -> None:
    settings.cors_origins = ["http://ui.example"]
    with TestClient(create_app(settings)) as c:
        did = upload(c, "ours.zip", episodes.zip(episodes.ours())).json()["id"]
        etag = c.get(f"/api/v1/demos/{did}").headers["etag"]
        thumb_etag = c.get(f"/api/v1/demos/{did}/frames/1/thumbnail").headers["etag"]
    origin = {"Origin": "http://ui.example"}
    requests = [
        (f"/api/v1/demos/{did}", {}),
        (f"/api/v1/demos/{did}", origin),
        (f"/api/v1/demos/{did}", {"If-None-Match": etag}),
        (f"/api/v1/demos/{did}/frames/1/thumbnail", {}),
        (f"/api/v1/demos/{did}/frames/1/thumbnail", {"If-None-Match": thumb_etag, **origin}),
        (f"/api/v1/demos/0{did}", {}),
        ("/api/v1/demos/77", {}),
        (f"/api/v1/demos/{did}/frames/9/thumbnail", {}),
        (f"/api/v1/demos/{2**63}", {}),
        (f"/api/v1/demos/{did}/frames/{2**63}/thumbnail", {}),
        ("/api/v1/demos/-1", {}),
    ]
    served.clear()
    fast = _answers(settings, requests)
    assert served == [u for u, _ in requests[:6]]  # the successful ones, and only those
    settings.hot_path = False
    served.clear()
    slow = _answers(settings, requests)
    assert served == []
    assert fast == slow
    assert [a[0] for a in fast] == [200, 200, 304, 200, 304, 200, 404, 404, 422, 422, 422]
    assert fast[1][2]["access-control-allow-origin"] == "http://ui.example"  # CORS wraps the shortcut


def test_the_shortcut_keeps_the_bearer_token_semantics(
    settings: Settings, episodes: Episodes, served: list[str]
) -> None:
    settings.api_token = "s3cret"
    ok = {"Authorization": "Bearer s3cret"}
    with TestClient(create_app(settings)) as c:
        r = upload(c, "ours.zip", episodes.zip(episodes.ours()), path="/api/v1/demos?token=s3cret")
        assert r.status_code == 201, r.text  # once seen failing under load without an id: say why if it recurs
        did = r.json()["id"]
        served.clear()
        for url in (f"/api/v1/demos/{did}", f"/api/v1/demos/{did}/frames/0/thumbnail"):
            assert c.get(url, headers=ok).status_code == 200
            assert c.get(url + "?token=s3cret").status_code == 200
            for headers, query in (
                ({}, ""),
                ({"Authorization": "Bearer wrong"}, ""),
                ({"Authorization": "Bearer s3cretX"}, ""),
                ({}, "?token=wrong"),
                ({}, "?token=s3cret&token=wrong"),
            ):
                r = c.get(url + query, headers=headers)
                assert (r.status_code, r.json()["detail"]) == (
                    401,
                    "missing or invalid bearer token (send 'Authorization: Bearer <DITTO_API_TOKEN>')",
                ), (headers, query)
            # the shortcut declines what it cannot decide cheaply; the route still accepts it
            assert c.get(url + "?token=s3cret", headers={"Authorization": "Basic eDp5"}).status_code == 200
        assert served == [
            f"/api/v1/demos/{did}",
            f"/api/v1/demos/{did}",
            f"/api/v1/demos/{did}/frames/0/thumbnail",
            f"/api/v1/demos/{did}/frames/0/thumbnail",
        ]
        # two Authorization headers: FastAPI reads the first (wrong); the shortcut must not serve the second
        r = c.get(
            f"/api/v1/demos/{did}",
            headers=[("Authorization", "Bearer wrong"), ("Authorization", "Bearer s3cret")],  # type: ignore[arg-type]
        )
        assert r.status_code == 401 and len(served) == 4


def test_the_shortcut_leaves_other_methods_and_paths_alone(
    client: TestClient, episodes: Episodes, served: list[str]
) -> None:
    did = upload(client, "ours.zip", episodes.zip(episodes.ours())).json()["id"]
    served.clear()
    client.head(f"/api/v1/demos/{did}")  # whatever FastAPI answers (the static mount's 404 here)
    assert client.get(f"/api/v1/demos/{did}/frames/0/rgb").status_code == 200
    assert client.get(f"/api/v1/demos/{did}/frames").status_code == 200
    assert client.get(f"/api/v1/demos/{did}/").status_code in (404, 307)
    assert client.patch(f"/api/v1/demos/{did}", json={"name": "x"}).json()["name"] == "x"
    assert served == []
    assert client.get(f"/api/v1/demos/{did}").json()["name"] == "x" and served == [f"/api/v1/demos/{did}"]
