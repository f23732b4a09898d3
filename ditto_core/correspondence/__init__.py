"""Pixel correspondences between two RGB images, restricted to a source mask (paper Sec. III-A/B, Table I).

``get_method(spec, **opts)`` builds one by name (``"dis"``, ``"xfeat"``, ``"sift+detect"``, ...);
every method is called as ``method(image_a, image_b, mask_a) -> Correspondences``.
"""

from ditto_core.correspondence.base import CorrespondenceMethod, Correspondences
from ditto_core.correspondence.registry import (
    DETECT_SUFFIX,
    METHOD_NAMES,
    MethodName,
    all_specs,
    get_method,
    method_options,
    parse_spec,
)

__all__ = [
    "Correspondences",
    "CorrespondenceMethod",
    "MethodName",
    "METHOD_NAMES",
    "DETECT_SUFFIX",
    "all_specs",
    "get_method",
    "method_options",
    "parse_spec",
]
