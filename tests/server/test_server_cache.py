"""The response cache of ``GET /demos/{id}`` and thumbnails: every write is visible right after it,
``Demo.version`` bookkeeping, ETag/304, and the 0002 migration on an existing database."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_testlib import Episodes, H, W, mask_png, upload
from sqlalchemy import inspect, select, text

from server.jobs.runner import context_for
from server.main import create_app
from server.services.cache import BodyCache, Cached, etag_matches
from server.services.tasks import write_masks
from server.settings import Settings
from storage.blobs import BlobStore
from storage.db import MIGRATIONS_DIR, Database
from storage.models import Demo, Frame, Mask, MaskSource

PNG = {"content-type": "image/png"}


def _get(client: TestClient, did: int) -> dict:
    r = client.get(f"/api/v1/demos/{did}")
    assert r.status_code == 200, r.text
    return r.json()


def _cache(client: TestClient) -> BodyCache:
    cache: BodyCache = client.app.state.ditto.cache  # type: ignore[attr-defined]
    return cache


def _served_from_cache(client: TestClient, did: int) -> dict:
    """GET twice; the second answer must come from the cache and equal the first."""
    first = _get(client, did)
    hits = _cache(client).hits
    assert _get(client, did) == first
    assert _cache(client).hits == hits + 1
    return first


def test_every_write_path_is_visible_right_after_it(client: TestClient, settings: Settings, demo: dict) -> None:
    did = demo["id"]
    assert _served_from_cache(client, did) == demo
    assert demo["mask_counts"] == {"object": 4, "secondary": 0, "hand": 0} and demo["bad_frames"] == []

    # PATCH /demos/{id}
    assert client.patch(f"/api/v1/demos/{did}", json={"name": "cup", "t_start": 0}).status_code == 200
    d = _get(client, did)
    assert (d["name"], d["t_start"]) == ("cup", 0)
    _served_from_cache(client, did)

    # PATCH a frame's bad flag (on and off)
    assert client.patch(f"/api/v1/demos/{did}/frames/2", json={"bad": True}).status_code == 200
    assert _get(client, did)["bad_frames"] == [2]
    _served_from_cache(client, did)
    assert client.patch(f"/api/v1/demos/{did}/frames/2", json={"bad": False}).status_code == 200
    assert _get(client, did)["bad_frames"] == []

    # PUT a new mask, then DELETE it
    m = np.zeros((H, W), bool)
    m[2:9, 3:7] = True
    r = client.put(f"/api/v1/demos/{did}/frames/0/masks/hand", content=mask_png(m), headers=PNG)
    assert r.status_code == 200, r.text
    assert _get(client, did)["mask_counts"]["hand"] == 1
    _served_from_cache(client, did)
    assert client.delete(f"/api/v1/demos/{did}/frames/0/masks/hand").status_code == 204
    assert _get(client, did)["mask_counts"]["hand"] == 0
    assert client.delete(f"/api/v1/demos/{did}/frames/1/masks/object").status_code == 204
    assert _get(client, did)["mask_counts"]["object"] == 3

    # segmentation results written by a job worker (its own engine, as another process has)
    ctx = context_for(settings)
    masks = {"secondary": {i: m for i in range(4)}, "object": {1: m}}
    assert write_masks(ctx, did, masks, source=MaskSource.AUTO, only_frames=None) == 5
    assert _get(client, did)["mask_counts"] == {"object": 4, "secondary": 4, "hand": 0}
    _served_from_cache(client, did)
    # a prompted re-segmentation of frame 0 replaces all its masks: a kind it has none for is deleted
    assert write_masks(ctx, did, {"object": {0: m, 1: m}}, source=MaskSource.PROMPT, only_frames={0}) == 1
    assert _get(client, did)["mask_counts"] == {"object": 4, "secondary": 3, "hand": 0}
    masks0 = client.get(f"/api/v1/demos/{did}/frames").json()[0]["masks"]
    assert [(x["kind"], x["source"]) for x in masks0] == [("object", "prompt")]
    _served_from_cache(client, did)
    with ctx.db.write() as s:  # any ORM write in another process, e.g. a bad flag
        s.scalars(select(Frame).where(Frame.demo_id == did, Frame.index == 3)).one().bad = True
    assert _get(client, did)["bad_frames"] == [3]
    ctx.db.dispose()

    # DELETE /demos/{id}
    assert client.delete(f"/api/v1/demos/{did}").status_code == 204
    r = client.get(f"/api/v1/demos/{did}")
    assert (r.status_code, r.json()) == (404, {"detail": f"demo {did} not found"})
    r = client.get(f"/api/v1/demos/{did}/frames/0/thumbnail")
    assert (r.status_code, r.json()) == (404, {"detail": f"demo {did} not found"})


def test_a_reused_demo_id_is_not_served_from_the_cache(client: TestClient, episodes: Episodes) -> None:
    first = upload(client, "first.zip", episodes.zip(episodes.ours())).json()
    assert _served_from_cache(client, first["id"])["name"] == "first"
    assert client.delete(f"/api/v1/demos/{first['id']}").status_code == 204
    second = upload(client, "second.zip", episodes.zip(episodes.generic())).json()
    assert second["id"] == first["id"]  # SQLite re-uses the largest rowid once it is deleted
    d = _get(client, second["id"])
    assert d["name"] == "second" and d["mask_counts"]["object"] == 0 and d == second


def test_demo_etag_and_304(client: TestClient, demo: dict) -> None:
    url = f"/api/v1/demos/{demo['id']}"
    r = client.get(url)
    etag = r.headers["etag"]
    assert etag.startswith('"') and r.headers["cache-control"] == "no-cache"
    assert r.headers["content-type"] == "application/json"
    for header in (etag, f"W/{etag}", f'"other", {etag}', "*"):
        r2 = client.get(url, headers={"If-None-Match": header})
        assert r2.status_code == 304 and r2.content == b"" and r2.headers["etag"] == etag
    assert client.get(url, headers={"If-None-Match": '"other"'}).status_code == 200
    client.patch(url, json={"name": "renamed"})
    r3 = client.get(url, headers={"If-None-Match": etag})
    assert r3.status_code == 200 and r3.json()["name"] == "renamed" and r3.headers["etag"] != etag
    client.patch(url, json={"name": demo["name"]})  # back to the same content: the same (content) tag
    assert client.get(url).headers["etag"] == etag


def test_thumbnails_are_the_stored_blobs(client: TestClient, settings: Settings, demo: dict) -> None:
    did = demo["id"]
    blobs = BlobStore(settings.blob_dir)
    db = Database(settings.resolved_database_url)
    with db.read() as s:
        shas = dict(s.execute(select(Frame.index, Frame.thumb_sha).where(Frame.demo_id == did)).all())
    db.dispose()
    for _ in range(2):  # miss, then hit
        for i, sha in shas.items():
            r = client.get(f"/api/v1/demos/{did}/frames/{i}/thumbnail")
            assert r.status_code == 200 and r.content == blobs.read(sha)
            assert r.headers["etag"] == f'"{sha}"' and r.headers["content-type"] == "image/jpeg"
            assert "immutable" in r.headers["cache-control"]
    assert _cache(client).get(("blob", shas[0])) is not None
    r = client.get(f"/api/v1/demos/{did}/frames/9/thumbnail")
    assert (r.status_code, r.json()["detail"]) == (404, f"frame 9 not found: demo {did} has frames 0..3")


def test_with_the_cache_off_answers_are_the_same(tmp_path: Path, settings: Settings, episodes: Episodes) -> None:
    settings.response_cache_bytes = 0
    with TestClient(create_app(settings)) as c:
        d = upload(c, "ours.zip", episodes.zip(episodes.ours())).json()
        assert _get(c, d["id"]) == d
        c.patch(f"/api/v1/demos/{d['id']}/frames/1", json={"bad": True})
        assert _get(c, d["id"])["bad_frames"] == [1]
        assert c.get(f"/api/v1/demos/{d['id']}/frames/1/thumbnail").status_code == 200
        assert len(_cache(c)) == 0


def test_body_cache_is_a_bounded_lru() -> None:
    cache = BodyCache(800)
    for k in range(10):
        cache.put(k, Cached(body=bytes(100), etag=f'"{k}"'))
    assert len(cache) == 8 and cache.size_bytes == 800 and cache.get(0) is None and cache.get(2) is not None
    cache.put("new", Cached(body=bytes(100), etag='"n"'))  # evicts the least recently used (3), not 2
    assert cache.get(3) is None and cache.get(2) is not None
    cache.put("big", Cached(body=bytes(101), etag='"b"'))  # over an eighth of the cache: not stored
    assert cache.get("big") is None and cache.size_bytes == 800
    assert BodyCache(0).get("x") is None
    assert etag_matches('W/"a", "b"', '"a"') and not etag_matches('"ab"', '"a"') and not etag_matches(None, '"a"')


def _demo_with_frame(db: Database) -> tuple[int, int]:
    with db.write() as s:
        d = Demo(name="d", layout="ours", width=4, height=3, fx=1.0, fy=1.0, cx=1.5, cy=1.0, num_frames=1)
        s.add(d)
        s.flush()
        f = Frame(demo_id=d.id, index=0, rgb_sha="a" * 64, depth_sha="b" * 64, thumb_sha="c" * 64)
        s.add(f)
        s.flush()
        return d.id, f.id


def test_demo_version_follows_every_orm_write(tmp_path: Path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'v.db'}")
    db.migrate()
    did, fid = _demo_with_frame(db)

    def version() -> int:
        row = db.fetch_one("SELECT version FROM demos WHERE id = :id", {"id": did})
        assert row is not None
        return int(row[0])

    v = version()
    with db.write() as s:
        s.get_one(Frame, fid).bad = True
    assert version() == v + 1
    with db.write() as s:
        s.add(Mask(frame_id=fid, kind="object", source="auto", sha="d" * 64))
    assert version() == v + 2
    with db.write() as s:
        s.scalars(select(Mask)).one().sha = "e" * 64
    assert version() == v + 3
    with db.write() as s:
        s.delete(s.scalars(select(Mask)).one())
    assert version() == v + 4
    with db.write() as s:
        demo = s.get_one(Demo, did)
        demo.t_stop = 0
        s.flush()
        assert demo.version == v + 5  # the in-session object is refreshed, not stale
    assert version() == v + 5
    with db.write() as s:  # setting an attribute to its current value is no change
        s.get_one(Frame, fid).bad = True
    with db.read() as s:  # reads change nothing
        s.scalars(select(Mask)).all()
    assert version() == v + 5
    with pytest.raises(RuntimeError), db.write() as s:  # a rolled-back change leaves no trace
        s.get_one(Frame, fid).bad = False
        s.flush()
        raise RuntimeError("abort")
    assert version() == v + 5
    with db.write() as s:  # and does not leak into the next transaction
        s.get_one(Demo, did).name = "e"
    assert version() == v + 6
    assert db.fetch_one("SELECT version FROM demos WHERE id = :id", {"id": 999}) is None
    db.dispose()


def test_migration_0002_upgrades_an_existing_database(tmp_path: Path, settings: Settings) -> None:
    from alembic import command
    from alembic.config import Config

    db = Database(settings.resolved_database_url)
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    with db.engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "0001")
    assert "version" not in {c["name"] for c in inspect(db.engine).get_columns("demos")}
    with db.engine.begin() as conn:  # a demo stored by the 0001 schema
        conn.execute(
            text(
                "INSERT INTO demos (id, name, layout, is_sample, width, height, fx, fy, cx, cy, num_frames, "
                "redirect, created_at) VALUES (1, 'old', 'ours', 0, 4, 3, 1, 1, 1.5, 1, 1, '{}', "
                "'2026-01-01 00:00:00.000000')"
            )
        )
        conn.execute(
            text(
                'INSERT INTO frames (id, demo_id, "index", rgb_sha, depth_sha, thumb_sha, bad) '
                f"VALUES (1, 1, 0, '{'a' * 64}', '{'b' * 64}', '{'c' * 64}', 0)"
            )
        )
    db.dispose()
    with TestClient(create_app(settings)) as c:  # create_app migrates to head
        assert inspect(c.app.state.ditto.db.engine).get_columns("demos")[-1]["name"] == "version"  # type: ignore[attr-defined]
        d = _get(c, 1)
        assert (d["name"], d["bad_frames"], d["created_at"]) == ("old", [], "2026-01-01T00:00:00Z")
        assert c.app.state.ditto.db.fetch_one("SELECT version FROM demos", {}) == (1,)  # type: ignore[attr-defined]
        assert c.patch("/api/v1/demos/1/frames/0", json={"bad": True}).status_code == 200
        assert _get(c, 1)["bad_frames"] == [0]
        assert c.app.state.ditto.db.fetch_one("SELECT version FROM demos", {}) == (2,)  # type: ignore[attr-defined]
