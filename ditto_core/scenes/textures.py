"""Procedural textures, built by MuJoCo itself (no image files), so flow and feature matchers find texture.

Each name maps a part's base colour to a MuJoCo ``<texture builtin=... mark=...>``:

- ``flat``: the plain colour (no texture).
- ``noise``: the colour with random dark speckles (sponges, cardboard, fabric).
- ``checker``: a two-tone checker with speckles (a printed label).
- ``label``: a colour/white checker with dense dark speckles (a can's label, a box print).
- ``wood``: a brown two-tone checker with grain-like speckles (table, peg, cabinet).
- ``fine``: light speckles on the colour (walls, ceramics).
"""

from __future__ import annotations

from collections.abc import Sequence

from ditto_core.errors import InvalidConfig

__all__ = ["TEXTURES", "texture_xml"]

TEXTURES: tuple[str, ...] = ("flat", "noise", "checker", "label", "wood", "fine")


def _fmt(c: Sequence[float]) -> str:
    return " ".join(f"{min(max(x, 0.0), 1.0):.3f}" for x in c)


def texture_xml(name: str, texture: str, rgba: Sequence[float], *, kind: str = "cube", size: int = 64) -> str | None:
    """The ``<texture>`` element for ``texture`` tinted by ``rgba``; None for ``flat``.

    ``kind``: ``cube`` for primitive geoms, ``2d`` for large planes/boxes with ``texuniform``.
    """
    if texture not in TEXTURES:
        raise InvalidConfig(f"unknown texture {texture!r}; valid textures are {', '.join(TEXTURES)}")
    if texture == "flat":
        return None
    r, g, b = (float(x) for x in rgba[:3])
    base = (r, g, b)
    dark = (r * 0.55, g * 0.55, b * 0.55)
    light = (r * 0.5 + 0.5, g * 0.5 + 0.5, b * 0.5 + 0.5)
    if texture == "noise":
        builtin, rgb1, rgb2, mark, prob = "flat", base, base, dark, 0.25
    elif texture == "checker":
        builtin, rgb1, rgb2, mark, prob = "checker", base, light, dark, 0.12
    elif texture == "label":
        builtin, rgb1, rgb2, mark, prob = "checker", base, (0.92, 0.92, 0.92), (0.08, 0.08, 0.08), 0.18
    elif texture == "wood":
        builtin, rgb1, rgb2, mark, prob = "checker", base, (r * 0.85, g * 0.85, b * 0.85), dark, 0.2
    else:  # fine
        builtin, rgb1, rgb2, mark, prob = "flat", base, base, light, 0.15
    return (
        f'<texture name="{name}" type="{kind}" builtin="{builtin}" rgb1="{_fmt(rgb1)}" rgb2="{_fmt(rgb2)}" '
        f'mark="random" markrgb="{_fmt(mark)}" random="{prob}" width="{size}" height="{size}"/>'
    )
