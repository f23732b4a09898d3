"""Correspondence methods by name: ``get_method("dis")``, ``get_method("xfeat+detect", max_keypoints=2048)``.

Spec strings are ``NAME`` or ``NAME+detect`` (the paper's "Detection" column of Table I: CNOS-like
re-detection, then the method on the crops). Heavy modules (torch models) are imported only when their
method is requested, so ``dis`` and ``sift`` work without torch.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from typing import Any, Literal, get_args

from ditto_core.correspondence.base import CorrespondenceMethod
from ditto_core.errors import InvalidConfig

__all__ = ["MethodName", "METHOD_NAMES", "DETECT_SUFFIX", "parse_spec", "get_method", "method_options", "all_specs"]

MethodName = Literal["dis", "xfeat", "xfeat-lighterglue", "sift", "aliked-lightglue", "raft", "loftr"]
METHOD_NAMES: tuple[str, ...] = get_args(MethodName)
DETECT_SUFFIX = "+detect"

# name -> (module, method class, config class, fixed options)
_REGISTRY: dict[str, tuple[str, str, str, dict[str, Any]]] = {
    "dis": ("dis_flow", "DisFlow", "DisFlowConfig", {}),
    "xfeat": ("xfeat", "XFeatMatcher", "XFeatConfig", {"lighterglue": False}),
    "xfeat-lighterglue": ("xfeat", "XFeatMatcher", "XFeatConfig", {"lighterglue": True}),
    "sift": ("sift", "SiftMatcher", "SiftConfig", {}),
    "aliked-lightglue": ("lightglue", "AlikedLightGlue", "AlikedLightGlueConfig", {}),
    "raft": ("raft", "RaftFlow", "RaftConfig", {}),
    "loftr": ("loftr", "LoftrMatcher", "LoftrConfig", {}),
}
assert set(_REGISTRY) == set(METHOD_NAMES)


def all_specs() -> tuple[str, ...]:
    """Every selectable spec: each method with and without re-detection (Table I's rows)."""
    return tuple(s for name in METHOD_NAMES for s in (name, name + DETECT_SUFFIX))


def parse_spec(spec: str) -> tuple[str, bool]:
    """``"xfeat+detect"`` -> ``("xfeat", True)``; ``"dis"`` -> ``("dis", False)``.

    Raises:
        InvalidConfig: the name is not a registered method (the message lists the valid options).
    """
    text = spec.strip().lower()
    detect = text.endswith(DETECT_SUFFIX)
    name = text[: -len(DETECT_SUFFIX)] if detect else text
    if name not in _REGISTRY:
        raise InvalidConfig(
            f"unknown correspondence method {spec!r}; valid options are {', '.join(METHOD_NAMES)}"
            f" (each optionally with '{DETECT_SUFFIX}')"
        )
    return name, detect


def _classes(name: str) -> tuple[Callable[..., CorrespondenceMethod], type, dict[str, Any]]:
    module_name, cls_name, cfg_name, fixed = _REGISTRY[name]
    module = importlib.import_module(f"ditto_core.correspondence.{module_name}")
    return getattr(module, cls_name), getattr(module, cfg_name), fixed


def method_options(name: str) -> tuple[str, ...]:
    """The option names ``get_method(name, **opts)`` accepts for method ``name`` (a spec, without detection)."""
    base, _ = parse_spec(name)
    _, cfg_cls, fixed = _classes(base)
    return tuple(f.name for f in dataclasses.fields(cfg_cls) if f.name not in fixed)


def get_method(spec: str, **opts: Any) -> CorrespondenceMethod:
    """Build the correspondence method a spec names.

    Args:
        spec: a method name from :data:`METHOD_NAMES`, optionally with ``"+detect"``.
        **opts: fields of the method's config dataclass (e.g. ``fb_threshold=2.0`` for ``dis``). With
            ``+detect``, options prefixed ``detect_`` go to :class:`~ditto_core.correspondence.detect.DetectConfig`
            (e.g. ``detect_detector="sift"``).

    Raises:
        InvalidConfig: unknown name or option (the message lists the valid ones) or an invalid option value.
    """
    name, detect = parse_spec(spec)
    method_cls, cfg_cls, fixed = _classes(name)
    detect_opts = {k[len("detect_") :]: v for k, v in opts.items() if detect and k.startswith("detect_")}
    method_opts = {k: v for k, v in opts.items() if not (detect and k.startswith("detect_"))}
    valid = [f.name for f in dataclasses.fields(cfg_cls) if f.name not in fixed]
    unknown = sorted(set(method_opts) - set(valid))
    if unknown:
        raise InvalidConfig(
            f"unknown option(s) {', '.join(unknown)} for correspondence method {name!r}; "
            f"valid options are {', '.join(valid) or '(none)'}"
        )
    method = method_cls(cfg_cls(**fixed, **method_opts))
    if not detect:
        return method
    from ditto_core.correspondence.detect import DetectConfig, DetectedMethod

    valid_d = [f.name for f in dataclasses.fields(DetectConfig)]
    unknown_d = sorted(set(detect_opts) - set(valid_d))
    if unknown_d:
        raise InvalidConfig(
            f"unknown detection option(s) {', '.join('detect_' + k for k in unknown_d)}; "
            f"valid options are {', '.join('detect_' + k for k in valid_d)}"
        )
    return DetectedMethod(method, DetectConfig(**detect_opts), name=name + DETECT_SUFFIX)
