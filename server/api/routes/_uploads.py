"""OpenAPI of the upload routes: a multipart body carrying one ``file``, and the errors an upload may get."""

from __future__ import annotations

from typing import Any

__all__ = ["UPLOAD_ERRORS", "upload_body"]

UPLOAD_ERRORS: dict[int | str, dict[str, Any]] = {
    400: {"description": "bad archive"},
    413: {"description": "too large"},
    415: {"description": "not .zip/.npz"},
    422: {"description": "invalid recording"},
}


def upload_body(description: str | None = None, *, json_schema: str | None = None) -> dict[str, Any]:
    """``openapi_extra`` of a route that takes a multipart upload of one ``file`` (described by ``description``)
    or, with ``json_schema``, a JSON body of that component schema instead."""
    file: dict[str, Any] = {"type": "string", "format": "binary"}
    if description is not None:
        file["description"] = description
    content: dict[str, Any] = {
        "multipart/form-data": {
            "schema": {"type": "object", "required": ["file"], "properties": {"file": file}},
        }
    }
    if json_schema is not None:
        content["application/json"] = {"schema": {"$ref": f"#/components/schemas/{json_schema}"}}
    return {"requestBody": {"required": True, "content": content}}
