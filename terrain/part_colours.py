"""One colour per part of the cross-section, for every picture and file that shows parts.

The site page (served by GET /v1/spec/part-colours), the section PNG's part band, the .3dm
layers and the GLB materials all read this table, so a part looks the same everywhere:
water-blue swale, the front face in the paper's orange, green crest, brown back face, grey
surroundings. sRGB, 0-255.
"""

from __future__ import annotations

from embank.terrain.parts import Part

PART_RGB: dict[Part, tuple[int, int, int]] = {
    Part.OUTSIDE: (160, 160, 160),
    Part.SWALE: (40, 110, 200),
    Part.FRONT_FACE: (230, 140, 30),
    Part.CREST: (60, 160, 70),
    Part.BACK_FACE: (140, 95, 55),
}


def part_hex(part: Part) -> str:
    """'#rrggbb' of a part's colour (what a browser or matplotlib takes)."""
    return "#{:02x}{:02x}{:02x}".format(*PART_RGB[part])


def part_colours_hex() -> dict[str, str]:
    """{part key: '#rrggbb'} of every part, 'outside' included, in label order."""
    return {p.key: part_hex(p) for p in Part}


def srgb_to_linear(channel_255: int) -> float:
    """An sRGB channel (0-255) as linear light in [0, 1] (IEC 61966-2-1), what glTF's
    baseColorFactor holds."""
    c = channel_255 / 255.0
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def linear_to_srgb(linear: float) -> int:
    """The inverse of srgb_to_linear, rounded to 0-255."""
    c = linear * 12.92 if linear <= 0.0031308 else 1.055 * linear ** (1 / 2.4) - 0.055
    return round(255 * c)
