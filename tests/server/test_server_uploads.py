"""Uploads: every supported layout is imported faithfully; every bad input is refused with a precise
message and leaves no rows, blobs or temp files behind."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_testlib import Episodes, H, W, frames, upload
from sqlalchemy import func, select

from server.main import create_app
from server.settings import Settings
from storage.blobs import BlobStore
from storage.models import Demo, Frame, LiveScene, Mask


def assert_nothing_stored(client: TestClient, settings: Settings) -> None:
    state = client.app.state.ditto  # type: ignore[attr-defined]
    with state.db.read() as s:
        for model in (Demo, Frame, Mask, LiveScene):
            assert s.scalar(select(func.count()).select_from(model)) == 0, model.__tablename__
    assert list(BlobStore(settings.blob_dir).iter_shas()) == []
    assert list((settings.blob_dir / ".tmp").iterdir()) == []
    assert list(settings.tmp_dir.iterdir()) == []


def _decode_png(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)


@pytest.mark.parametrize("layout", ["ditto", "ours", "generic", "npz", "ditto-unwrapped"])
def test_upload_every_layout_round_trips(client: TestClient, episodes: Episodes, layout: str) -> None:
    if layout == "npz":
        name, data = "rec.npz", episodes.npz().read_bytes()
    elif layout == "ditto-unwrapped":
        name, data = "ep.zip", episodes.zip(episodes.ditto(), wrap=False)
    else:
        name, data = f"{layout}.zip", episodes.zip(getattr(episodes, layout)())
    r = upload(client, name, data)
    assert r.status_code == 201, r.text
    demo = r.json()
    assert demo["num_frames"] == 4
    assert demo["intrinsics"] == {"fx": 30.0, "fy": 30.0, "cx": 15.5, "cy": 11.5, "width": W, "height": H}
    assert demo["layout"] == {"ditto-unwrapped": "ditto"}.get(layout, layout)
    assert demo["name"] == Path(name).stem
    if layout.startswith("ditto") or layout == "ours":
        assert (demo["t_start"], demo["t_stop"]) == (1, 2)
    has_masks = layout in ("ours", "npz")
    assert demo["mask_counts"] == {"object": 4 if has_masks else 0, "secondary": 0, "hand": 0}

    rgb, depth, masks = frames()
    did = demo["id"]
    for i in (0, 3):
        png = client.get(f"/api/v1/demos/{did}/frames/{i}/rgb")
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        np.testing.assert_array_equal(cv2.cvtColor(_decode_png(png.content), cv2.COLOR_BGR2RGB), rgb[i])
        d = client.get(f"/api/v1/demos/{did}/frames/{i}/depth")
        assert d.headers["x-depth-scale"] == "0.001"
        np.testing.assert_allclose(_decode_png(d.content) / 1000.0, depth[i], atol=5e-4)
        t = client.get(f"/api/v1/demos/{did}/frames/{i}/thumbnail")
        assert t.status_code == 200 and t.headers["content-type"] == "image/jpeg"
        m = client.get(f"/api/v1/demos/{did}/frames/{i}/masks/object")
        if has_masks:
            assert m.status_code == 200 and m.headers["x-mask-source"] == "imported"
            np.testing.assert_array_equal(_decode_png(m.content) > 0, masks[i])
        else:
            assert m.status_code == 404
            assert m.json()["detail"] == f"frame {i} of demo {did} has no object mask"
    # temp files are gone after a successful import too
    assert list(client.app.state.ditto.settings.tmp_dir.iterdir()) == []  # type: ignore[attr-defined]


def _zip(entries: dict[str, bytes], *, symlink: str | None = None, method: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
        if symlink:
            info = zipfile.ZipInfo(symlink)
            info.external_attr = 0o120777 << 16
            zf.writestr(info, "/etc/passwd")
    return buf.getvalue()


def _bad_inputs(ep: Episodes) -> list[tuple[str, str, bytes, str, int, str]]:
    good = ep.zip(ep.ditto())
    return [
        (
            "truncated zip",
            "ep.zip",
            good[: len(good) // 2],
            "application/zip",
            400,
            "ep.zip: not a readable zip archive",
        ),
        (
            "zip-slip entry",
            "slip.zip",
            _zip({"ep/rgb/00000.png": b"x", "../../evil.txt": b"owned"}),
            "application/zip",
            400,
            "unsafe entry '../../evil.txt' in the archive: '..' escapes the extraction directory",
        ),
        (
            "absolute entry",
            "abs.zip",
            _zip({"/etc/evil": b"x"}),
            "application/zip",
            400,
            "unsafe entry '/etc/evil' in the archive: absolute path",
        ),
        ("symlink entry", "link.zip", _zip({"a.txt": b"x"}, symlink="ep/link"), "application/zip", 400, "slink.zip"),
        (
            "zip bomb",
            "bomb.zip",
            _zip({"ep/depth/00000.npy": bytes(16 * 1024 * 1024)}, method=zipfile.ZIP_BZIP2),
            "application/zip",
            400,
            "(zip bomb?)",
        ),
        (
            "rgb/depth size mismatch",
            "mismatch.zip",
            ep.zip(ep.generic("gen_mismatch", depth_size=(16, 12))),
            "application/zip",
            422,
            "size mismatch",
        ),
        (
            "rgb/depth count mismatch",
            "count.zip",
            ep.zip(ep.ditto("ditto_count", depth_n=3)),
            "application/zip",
            422,
            "frame count mismatch: 4 rgb frames",
        ),
        (
            "missing intrinsics",
            "noK.zip",
            ep.zip(ep.ditto("ditto_noK", intrinsics=False)),
            "application/zip",
            422,
            "no intrinsics",
        ),
        (
            "npz without intrinsics",
            "noK.npz",
            ep.npz("noK.npz", with_k=False).read_bytes(),
            "application/octet-stream",
            422,
            "no intrinsics",
        ),
        (
            "wrong content type",
            "notes.txt",
            b"hello",
            "text/plain",
            415,
            "unsupported upload 'notes.txt' (text/plain): expected a .zip archive of an episode or an .npz file",
        ),
        ("empty archive", "empty.zip", _zip({}), "application/zip", 422, "no RGB frames"),
    ]


@pytest.mark.parametrize("case", range(11))
def test_bad_upload_is_refused_and_leaves_nothing(
    client: TestClient, settings: Settings, episodes: Episodes, case: int
) -> None:
    label, name, data, ctype, code, detail = _bad_inputs(episodes)[case]
    if label == "symlink entry":
        name, detail = "link.zip", "link.zip: entry 'ep/link' is a symbolic link; links are not accepted"
    r = upload(client, name, data, ctype)
    assert r.status_code == code, (label, r.text)
    assert detail in r.json()["detail"], (label, r.json())
    assert str(settings.data_dir) not in r.json()["detail"], "private paths must not leak into messages"
    assert_nothing_stored(client, settings)
    assert not (settings.data_dir.parent / "evil.txt").exists()


def test_oversize_upload_is_refused_while_streaming(tmp_path: Path, episodes: Episodes) -> None:
    settings = Settings(
        data_dir=tmp_path / "d", sample_demo=False, viewer=False, max_upload_bytes=2000, blob_fsync=False
    )
    with TestClient(create_app(settings)) as client:
        data = episodes.zip(episodes.ditto())
        assert len(data) > 2000
        r = upload(client, "big.zip", data)
        assert r.status_code == 413
        assert r.json()["detail"] == "upload exceeds the limit of 2000 bytes (DITTO_MAX_UPLOAD_BYTES)"
        assert_nothing_stored(client, settings)


def test_too_many_entries(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "d", sample_demo=False, viewer=False, max_zip_entries=3, blob_fsync=False)
    with TestClient(create_app(settings)) as client:
        r = upload(client, "many.zip", _zip({f"f{i}.txt": b"x" for i in range(5)}))
        assert r.status_code == 400
        assert r.json()["detail"] == "many.zip: 5 entries, more than the limit of 3"
        assert_nothing_stored(client, settings)


def test_not_multipart_and_missing_field(client: TestClient, settings: Settings) -> None:
    r = client.post("/api/v1/demos", json={"file": "x"})
    assert r.status_code == 415
    assert r.json()["detail"] == (
        "expected a multipart/form-data request with a 'file' field (a .zip or .npz file), "
        "got content type 'application/json'"
    )
    r = client.post("/api/v1/demos", files={"other": ("a.zip", b"PK", "application/zip")})
    assert r.status_code == 422
    assert r.json()["detail"] == "missing multipart field 'file' with a file (a .zip or .npz)"
    assert_nothing_stored(client, settings)


def test_pickled_npz_is_refused(client: TestClient, settings: Settings, tmp_path: Path) -> None:
    p = tmp_path / "evil.npz"
    rgb, depth, _ = frames()
    np.savez(p, rgb=np.array([rgb], dtype=object), depth=depth, K=np.eye(3))
    r = upload(client, "evil.npz", p.read_bytes())
    assert r.status_code == 422
    assert "pickle" in r.json()["detail"].lower()
    assert_nothing_stored(client, settings)


def test_live_upload(client: TestClient, episodes: Episodes) -> None:
    r = upload(client, "live.npz", episodes.npz().read_bytes(), path="/api/v1/live")
    assert r.status_code == 201, r.text
    live = r.json()
    assert live["source"] == "upload" and live["intrinsics"]["width"] == W
    assert client.get(live["rgb_url"]).status_code == 200
    assert client.get(live["thumbnail_url"]).headers["content-type"] == "image/jpeg"
    r = client.get(f"/api/v1/live/{live['id']}/bogus")
    assert r.status_code == 404 and r.json()["detail"] == "unknown image 'bogus': valid are rgb, depth, thumbnail"
    r = client.post("/api/v1/live", content=b"x", headers={"content-type": "text/plain"})
    assert r.status_code == 415
    assert r.json()["detail"].startswith("expected multipart/form-data (an uploaded observation) or application/json")


@pytest.mark.parametrize("damage", ["depth size", "rgb bytes"])
def test_a_damaged_later_frame_is_refused_by_the_upload_name(
    client: TestClient, settings: Settings, episodes: Episodes, damage: str
) -> None:
    """Frames after the first are read lazily while storing: their errors must name the upload too."""
    ep = episodes.ditto(f"late_{damage.replace(' ', '_')}")
    if damage == "depth size":
        np.save(ep / "depth" / "00002.npy", np.ones((H // 2, W // 2, 1), np.float32))
        detail = "late.zip/depth/00002.npy: size mismatch"
    else:
        (ep / "rgb" / "00002.png").write_bytes(b"not a png")
        detail = "late.zip/rgb/00002.png: unreadable image"
    r = upload(client, "late.zip", episodes.zip(ep, wrap=False))
    assert r.status_code == 422, r.text
    assert r.json()["detail"].startswith(detail), r.json()
    assert str(settings.data_dir.resolve()) not in r.json()["detail"]
    assert_nothing_stored(client, settings)
