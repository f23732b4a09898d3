"""20 concurrent clients upload and read against a real uvicorn server: no errors, no "database is locked"."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import httpx
from server_testlib import Episodes, LiveServer

from server.main import create_app
from server.settings import Settings


def test_twenty_concurrent_uploads_and_reads(settings: Settings, episodes: Episodes) -> None:
    archives = [episodes.zip(episodes.ours(f"ep{i}")) for i in range(20)]
    with LiveServer(create_app(settings)) as base:

        def client_session(i: int) -> list[tuple[str, int, str]]:
            out = []
            with httpx.Client(base_url=base, timeout=60) as c:
                r = c.post("/api/v1/demos", files={"file": (f"ep{i}.zip", archives[i], "application/zip")})
                out.append(("upload", r.status_code, r.text))
                did = r.json().get("id") if r.status_code == 201 else None
                for _ in range(3):
                    r = c.get("/api/v1/demos")
                    out.append(("list", r.status_code, r.text[:200]))
                    if did is not None:
                        r = c.get(f"/api/v1/demos/{did}")
                        out.append(("get", r.status_code, r.text[:200]))
                        r = c.get(f"/api/v1/demos/{did}/frames/{i % 4}/thumbnail")
                        out.append(("thumb", r.status_code, ""))
                        r = c.patch(f"/api/v1/demos/{did}/frames/{i % 4}", json={"bad": True})
                        out.append(("patch", r.status_code, r.text[:200]))
            return out

        with ThreadPoolExecutor(max_workers=20) as pool:
            results = [x for xs in pool.map(client_session, range(20)) for x in xs]
        failures = [r for r in results if r[1] >= 300 or "locked" in r[2]]
        assert failures == []
        assert sum(1 for r in results if r[0] == "upload") == 20
        with httpx.Client(base_url=base) as c:
            demos = c.get("/api/v1/demos").json()
        assert len(demos) == 20
        assert all(len(d["bad_frames"]) == 1 for d in demos)
