"""What the world is made of: object categories, their looks, and surface materials.

Every object is drawn as a camera-facing billboard whose silhouette is a half-width
profile over its height (8 knots, linearly interpolated), two colour zones split at a
height fraction, a texture pattern and cylindrical shading. Each of the 12 ObjectNav
categories has its own profile, size, height above the floor, colour family and
pattern, so that recognising one takes its shape as well as its colour; instances
vary in size, colour and pattern phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# docs/protocol.md: the 12 targets, sorted; the goal sensor is the index in this tuple.
CATEGORIES = (
    "AlarmClock",
    "Apple",
    "BaseballBat",
    "BasketBall",
    "Bowl",
    "GarbageCan",
    "HousePlant",
    "Laptop",
    "Mug",
    "SprayBottle",
    "Television",
    "Vase",
)
NUM_CATEGORIES = len(CATEGORIES)
DISTRACTORS = ("Book", "Box", "FloorLamp", "Bottle")
ALL_KINDS = CATEGORIES + DISTRACTORS

# Texture patterns of object surfaces (see render._object_pattern).
PLAIN, BANDS, RIBS, SEAMS, LEAVES, SCREEN = range(6)


@dataclass(frozen=True)
class Look:
    profile: tuple[float, ...]  # 8 half-width fractions, bottom (v=0) to top (v=1)
    half_width_m: float
    height_m: float
    on_table: bool  # placed on low furniture (else on the floor, blocking its cell)
    bottom_rgb: tuple[int, int, int]  # colour zone below `split`
    top_rgb: tuple[int, int, int]  # colour zone above `split`
    split: float
    pattern: int
    pattern_freq: float


LOOKS = {
    "AlarmClock": Look(
        (0.6, 1, 1, 1, 1, 1, 0.9, 0.4), 0.08, 0.12, True, (200, 30, 30), (235, 235, 225), 0.2, SCREEN, 3.0
    ),
    "Apple": Look(
        (0.3, 0.8, 0.97, 1, 0.97, 0.85, 0.55, 0.15), 0.045, 0.085, True, (190, 20, 25), (120, 160, 40), 0.85, PLAIN, 1.0
    ),
    "BaseballBat": Look(
        (0.3, 0.32, 0.38, 0.5, 0.65, 0.8, 0.95, 1.0),
        0.035,
        0.82,
        False,
        (185, 140, 85),
        (205, 160, 100),
        0.5,
        RIBS,
        9.0,
    ),
    "BasketBall": Look(
        (0.3, 0.8, 0.97, 1, 0.97, 0.8, 0.55, 0.25), 0.12, 0.24, False, (220, 100, 20), (220, 100, 20), 0.5, SEAMS, 3.0
    ),
    "Bowl": Look(
        (0.45, 0.62, 0.76, 0.86, 0.93, 0.98, 1, 1), 0.09, 0.07, True, (240, 240, 235), (70, 110, 190), 0.8, BANDS, 2.0
    ),
    "GarbageCan": Look(
        (0.8, 0.83, 0.86, 0.9, 0.93, 0.96, 1, 1), 0.17, 0.45, False, (90, 95, 100), (60, 65, 70), 0.9, RIBS, 7.0
    ),
    "HousePlant": Look(
        (0.35, 0.4, 0.45, 0.85, 1, 0.95, 0.7, 0.3), 0.22, 0.75, False, (170, 85, 45), (40, 130, 45), 0.35, LEAVES, 9.0
    ),
    "Laptop": Look(
        (1, 1, 0.95, 0.95, 0.95, 0.95, 0.95, 0.95), 0.17, 0.22, True, (175, 175, 180), (30, 35, 45), 0.12, SCREEN, 1.0
    ),
    "Mug": Look((0.8, 1, 1, 1, 1, 1, 1, 0.95), 0.05, 0.1, True, (60, 120, 200), (235, 235, 230), 0.55, BANDS, 1.0),
    "SprayBottle": Look(
        (0.55, 0.6, 0.6, 0.6, 0.55, 0.3, 0.5, 0.35), 0.05, 0.26, True, (60, 180, 210), (245, 245, 245), 0.62, PLAIN, 1.0
    ),
    "Television": Look((0.25, 0.25, 1, 1, 1, 1, 1, 1), 0.38, 0.6, True, (40, 40, 40), (15, 20, 30), 0.2, SCREEN, 1.0),
    "Vase": Look(
        (0.55, 0.85, 1, 0.8, 0.5, 0.38, 0.48, 0.6), 0.1, 0.32, True, (40, 70, 160), (225, 225, 240), 0.45, BANDS, 5.0
    ),
    "Book": Look((1, 1, 1, 1, 1, 1, 1, 1), 0.1, 0.04, True, (140, 40, 60), (230, 220, 200), 0.3, BANDS, 4.0),
    "Box": Look((1, 1, 1, 1, 1, 1, 1, 0.98), 0.2, 0.3, False, (180, 140, 95), (165, 125, 80), 0.5, PLAIN, 1.0),
    "FloorLamp": Look(
        (0.5, 0.08, 0.08, 0.08, 0.08, 0.75, 1, 0.7), 0.18, 1.5, False, (50, 50, 50), (245, 230, 190), 0.62, PLAIN, 1.0
    ),
    "Bottle": Look(
        (0.9, 1, 1, 1, 0.9, 0.45, 0.35, 0.35), 0.04, 0.28, True, (30, 110, 50), (30, 110, 50), 0.5, PLAIN, 1.0
    ),
}


def look_table() -> dict[str, np.ndarray]:
    """The catalog as arrays indexed by kind id (0..11 targets, then distractors)."""
    looks = [LOOKS[name] for name in ALL_KINDS]
    return {
        "profile": np.array([lk.profile for lk in looks], np.float32),  # (K, 8)
        "split": np.array([lk.split for lk in looks], np.float32),
        "pattern": np.array([lk.pattern for lk in looks], np.int32),
        "pattern_freq": np.array([lk.pattern_freq for lk in looks], np.float32),
    }


# Surface materials: an RGB base colour and a pattern id, varied per room.
WALL_PLAIN, WALL_STRIPES, WALL_TILES, WALL_PANELS = range(4)
WALL_MATERIALS = np.array(
    [  # r, g, b, pattern
        (225, 220, 205, WALL_PLAIN),
        (190, 205, 215, WALL_STRIPES),
        (230, 200, 175, WALL_PLAIN),
        (175, 190, 160, WALL_PANELS),
        (235, 235, 240, WALL_TILES),
        (200, 170, 190, WALL_STRIPES),
        (160, 175, 200, WALL_PLAIN),
        (215, 195, 150, WALL_PANELS),
    ],
    np.float32,
)
FLOOR_PLANKS, FLOOR_TILES, FLOOR_CARPET = range(3)
FLOOR_MATERIALS = np.array(
    [
        (150, 105, 65, FLOOR_PLANKS),
        (190, 150, 100, FLOOR_PLANKS),
        (200, 200, 195, FLOOR_TILES),
        (120, 120, 130, FLOOR_TILES),
        (140, 60, 55, FLOOR_CARPET),
        (85, 100, 120, FLOOR_CARPET),
    ],
    np.float32,
)
FURNITURE_MATERIALS = np.array(
    [  # low (tables, beds, sofas) and tall (cabinets)
        (120, 80, 50),
        (95, 60, 40),
        (170, 130, 90),
        (60, 60, 65),
        (150, 40, 40),
        (70, 90, 140),
        (210, 205, 195),
        (100, 120, 80),
    ],
    np.float32,
)
CEILING_RGB = np.array((240, 240, 235), np.float32)

# Low furniture heights (m): coffee table, sofa, bed, dining table, TV stand.
LOW_FURNITURE_HEIGHTS = (0.4, 0.45, 0.55, 0.75, 0.5)
