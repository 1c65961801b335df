"""The catalogue: room types, colours and object categories, as data.

Each object category has a shape recipe made of primitives in the unit box of the object
(x: width 0..1, y: depth 0..1 with the front at y = 1, z: height 0..1), scaled to the sampled
size; room affinities (relative weights per room type); size ranges in metres; the colours it may
take; and one placement rule:

- ``wall``: back against a wall;  ``corner``: in a corner;  ``middle``: away from the walls;
- ``beside``: on the floor next to an object of a ``supports`` category (a nightstand by a bed);
- ``on``: resting on the top of a ``supports`` object (a kettle on a counter);
- ``above``: hanging above a ``supports`` object (a mirror above a sink), ``ceiling`` ones
  hang from the ceiling (a chandelier above a dining table).

A part's colour role is ``main`` (the object's named colour) or one of :data:`PART_RGB`.
"""

from __future__ import annotations

from dataclasses import dataclass

# The named colours answers use, with the RGB each object of that colour is painted in.
COLORS: dict[str, tuple[int, int, int]] = {
    "black": (28, 28, 30),
    "white": (238, 238, 236),
    "gray": (125, 125, 128),
    "red": (200, 32, 32),
    "orange": (240, 128, 20),
    "yellow": (240, 210, 35),
    "green": (40, 155, 50),
    "blue": (35, 70, 200),
    "purple": (125, 50, 170),
    "pink": (240, 140, 185),
    "brown": (115, 68, 30),
    "beige": (215, 195, 155),
}

# Fixed colours of secondary parts (legs, screens, wheels...).
PART_RGB: dict[str, tuple[int, int, int]] = {
    "metal": (170, 172, 178),
    "dark": (48, 48, 52),
    "wood": (150, 105, 62),
    "glass": (150, 200, 222),
    "cream": (236, 230, 214),
    "water": (60, 140, 205),
    "leaf": (46, 125, 40),
    "soil": (88, 60, 38),
    "tire": (22, 22, 22),
    "screen": (14, 16, 28),
    "flame": (250, 150, 40),
}

# Room types; ``HALLWAY_TYPES`` are corridor-like rooms that questions ignore.
ROOM_TYPES = (
    "living_room",
    "kitchen",
    "dining_room",
    "bedroom",
    "bathroom",
    "garage",
    "gym",
    "balcony",
    "hallway",
)
HALLWAY_TYPES = frozenset({"hallway"})

# Floor and wall colours per room type (a little jitter is added per house).
ROOM_STYLE: dict[str, tuple[tuple[int, int, int], tuple[int, int, int]]] = {
    "living_room": ((160, 120, 80), (225, 215, 195)),
    "kitchen": ((200, 200, 190), (235, 235, 220)),
    "dining_room": ((140, 100, 65), (230, 210, 200)),
    "bedroom": ((175, 140, 105), (205, 215, 230)),
    "bathroom": ((210, 225, 230), (225, 240, 245)),
    "garage": ((110, 110, 108), (180, 180, 175)),
    "gym": ((70, 80, 90), (215, 225, 215)),
    "balcony": ((150, 140, 130), (200, 200, 200)),
    "hallway": ((165, 150, 130), (230, 225, 215)),
}
CEILING_RGB = (245, 245, 242)
EXTERIOR_RGB = (205, 200, 190)

# Semantic classes that are not objects; object categories follow from id len(STRUCTURE) + 1.
STRUCTURE = ("wall", "floor", "ceiling")

Part = tuple[str, float, float, float, float, float, float, str]  # prim, x0 x1 y0 y1 z0 z1, role


@dataclass(frozen=True)
class Category:
    """One object category of the catalogue (see the module docstring)."""

    name: str
    placement: str
    rooms: dict[str, float]
    size: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    colors: tuple[str, ...]
    parts: tuple[Part, ...]
    supports: tuple[str, ...] = ()
    max_per_room: int = 1
    ceiling: bool = False

    @property
    def unit_parts(self) -> tuple[Part, ...]:
        """``parts`` rescaled so that together they span exactly the unit box.

        Recipes may let knobs and handles stand a little proud of 0..1; rescaling keeps the
        object's recorded size equal to the extent of what is drawn.
        """
        lo = [min(p[1 + 2 * k] for p in self.parts) for k in range(3)]
        hi = [max(p[2 + 2 * k] for p in self.parts) for k in range(3)]

        def fit(v: float, k: int) -> float:
            return (v - lo[k]) / (hi[k] - lo[k])

        return tuple(
            (
                p[0],
                fit(p[1], 0),
                fit(p[2], 0),
                fit(p[3], 1),
                fit(p[4], 1),
                fit(p[5], 2),
                fit(p[6], 2),
                p[7],
            )
            for p in self.parts
        )


def _legs(z1: float, t: float = 0.08, role: str = "main") -> tuple[Part, ...]:
    """Four box legs at the corners of the unit footprint, up to height ``z1``."""
    return tuple(
        ("box", x, x + t, y, y + t, 0.0, z1, role) for x in (0.0, 1 - t) for y in (0.0, 1 - t)
    )


_ALL = tuple(COLORS)
_WOODY = ("brown", "beige", "black", "white", "gray")
_FABRIC = ("red", "blue", "green", "gray", "beige", "brown", "black", "purple", "pink", "orange")
_APPLIANCE = ("white", "gray", "black", "red", "blue")
_BRIGHT = ("red", "orange", "yellow", "green", "blue", "purple", "pink", "white", "black")

CATEGORIES: tuple[Category, ...] = (
    # --- living room ---------------------------------------------------------------------------
    Category(
        "sofa",
        "wall",
        {"living_room": 3.0, "bedroom": 0.2},
        ((1.6, 2.4), (0.8, 1.0), (0.75, 0.9)),
        _FABRIC,
        (
            ("box", 0, 1, 0, 1, 0.1, 0.5, "main"),
            ("box", 0, 1, 0, 0.3, 0.5, 1, "main"),
            ("box", 0, 0.1, 0.3, 1, 0.5, 0.75, "main"),
            ("box", 0.9, 1, 0.3, 1, 0.5, 0.75, "main"),
            *_legs(0.1, 0.05, "dark"),
        ),
    ),
    Category(
        "armchair",
        "corner",
        {"living_room": 2.0, "bedroom": 0.5},
        ((0.75, 0.95), (0.75, 0.95), (0.8, 1.0)),
        _FABRIC,
        (
            ("box", 0, 1, 0, 1, 0.1, 0.45, "main"),
            ("box", 0, 1, 0, 0.25, 0.45, 1, "main"),
            ("box", 0, 0.15, 0.25, 1, 0.45, 0.7, "main"),
            ("box", 0.85, 1, 0.25, 1, 0.45, 0.7, "main"),
            *_legs(0.1, 0.08, "dark"),
        ),
    ),
    Category(
        "coffee_table",
        "middle",
        {"living_room": 2.5},
        ((0.9, 1.3), (0.5, 0.7), (0.4, 0.48)),
        _WOODY,
        (("box", 0, 1, 0, 1, 0.85, 1, "main"), *_legs(0.85, 0.07)),
    ),
    Category(
        "tv_stand",
        "wall",
        {"living_room": 2.5, "bedroom": 0.5},
        ((1.2, 1.8), (0.4, 0.5), (0.45, 0.6)),
        _WOODY,
        (
            ("box", 0, 1, 0, 1, 0.1, 1, "main"),
            ("box", 0.05, 0.95, 0.97, 1.0, 0.2, 0.9, "dark"),
            *_legs(0.1, 0.05, "dark"),
        ),
    ),
    Category(
        "television",
        "on",
        {"living_room": 3.0, "bedroom": 0.6},
        ((0.9, 1.3), (0.18, 0.25), (0.55, 0.8)),
        ("black", "gray", "white", "red", "blue"),
        (
            ("box", 0.4, 0.6, 0.2, 0.8, 0, 0.05, "main"),
            ("box", 0.47, 0.53, 0.3, 0.6, 0.05, 0.2, "main"),
            ("box", 0, 1, 0.3, 0.7, 0.2, 1, "main"),
            ("box", 0.04, 0.96, 0.7, 0.74, 0.25, 0.95, "screen"),
        ),
        supports=("tv_stand",),
    ),
    Category(
        "bookshelf",
        "wall",
        {"living_room": 1.5, "bedroom": 1.0, "hallway": 0.3},
        ((0.8, 1.2), (0.3, 0.4), (1.6, 2.0)),
        _WOODY,
        (
            ("box", 0, 0.06, 0, 1, 0, 1, "main"),
            ("box", 0.94, 1, 0, 1, 0, 1, "main"),
            ("box", 0, 1, 0, 0.1, 0, 1, "main"),
            *(
                ("box", 0.06, 0.94, 0.1, 1, z, z + 0.03, "main")
                for z in (0.0, 0.25, 0.5, 0.75, 0.97)
            ),
            ("box", 0.1, 0.5, 0.15, 0.9, 0.03, 0.2, "red"),
            ("box", 0.5, 0.85, 0.15, 0.9, 0.28, 0.45, "blue"),
            ("box", 0.15, 0.7, 0.15, 0.9, 0.53, 0.7, "cream"),
        ),
    ),
    Category(
        "floor_lamp",
        "corner",
        {"living_room": 1.5, "bedroom": 0.8},
        ((0.35, 0.45), (0.35, 0.45), (1.5, 1.8)),
        ("white", "beige", "black", "yellow", "orange"),
        (
            ("cyl", 0.1, 0.9, 0.1, 0.9, 0, 0.04, "dark"),
            ("cyl", 0.45, 0.55, 0.45, 0.55, 0.04, 0.8, "metal"),
            ("cone", 0, 1, 0, 1, 0.75, 1, "main"),
        ),
    ),
    Category(
        "plant",
        "corner",
        {"living_room": 1.5, "balcony": 2.5, "hallway": 0.8, "dining_room": 0.6, "bathroom": 0.3},
        ((0.4, 0.6), (0.4, 0.6), (0.7, 1.4)),
        ("red", "blue", "white", "gray", "brown", "orange", "black"),
        (
            ("cyl", 0.2, 0.8, 0.2, 0.8, 0, 0.3, "main"),
            ("cyl", 0.45, 0.55, 0.45, 0.55, 0.3, 0.5, "soil"),
            ("sphere", 0, 1, 0, 1, 0.4, 1, "leaf"),
        ),
    ),
    Category(
        "fireplace",
        "wall",
        {"living_room": 1.0},
        ((1.2, 1.6), (0.4, 0.5), (1.0, 1.2)),
        ("white", "gray", "red", "brown", "black", "beige"),
        (
            ("box", 0, 1, 0, 1, 0.85, 1, "main"),
            ("box", 0, 0.2, 0, 1, 0, 0.85, "main"),
            ("box", 0.8, 1, 0, 1, 0, 0.85, "main"),
            ("box", 0.2, 0.8, 0, 0.5, 0.6, 0.85, "main"),
            ("box", 0.2, 0.8, 0, 0.3, 0, 0.6, "dark"),
            ("box", 0.35, 0.65, 0.35, 0.55, 0, 0.2, "flame"),
        ),
    ),
    Category(
        "piano",
        "wall",
        {"living_room": 1.0, "dining_room": 0.3},
        ((1.4, 1.6), (0.55, 0.65), (1.1, 1.3)),
        ("black", "brown", "white"),
        (
            ("box", 0, 1, 0, 0.55, 0, 1, "main"),
            ("box", 0, 1, 0.55, 1, 0.55, 0.65, "main"),
            ("box", 0.03, 0.97, 0.6, 1.0, 0.65, 0.69, "cream"),
            ("box", 0, 0.05, 0.55, 1, 0, 0.55, "main"),
            ("box", 0.95, 1, 0.55, 1, 0, 0.55, "main"),
        ),
    ),
    Category(
        "vase",
        "on",
        {"living_room": 1.2, "dining_room": 1.0, "hallway": 0.3, "bedroom": 0.3},
        ((0.15, 0.25), (0.15, 0.25), (0.25, 0.45)),
        _BRIGHT,
        (
            ("cyl", 0.2, 0.8, 0.2, 0.8, 0, 0.15, "main"),
            ("sphere", 0, 1, 0, 1, 0.1, 0.75, "main"),
            ("cyl", 0.3, 0.7, 0.3, 0.7, 0.7, 1, "main"),
        ),
        supports=("coffee_table", "dining_table", "sideboard", "side_table", "dresser"),
    ),
    Category(
        "fish_tank",
        "wall",
        {"living_room": 0.8, "dining_room": 0.3},
        ((0.9, 1.3), (0.4, 0.5), (1.1, 1.3)),
        ("black", "white", "brown", "blue"),
        (
            ("box", 0, 1, 0, 1, 0, 0.55, "main"),
            ("box", 0, 1, 0, 1, 0.55, 0.6, "dark"),
            ("box", 0.02, 0.98, 0.02, 0.98, 0.6, 0.95, "water"),
            ("box", 0, 1, 0, 1, 0.95, 1, "dark"),
            ("sphere", 0.3, 0.4, 0.4, 0.6, 0.7, 0.78, "orange"),
            ("sphere", 0.6, 0.7, 0.4, 0.6, 0.8, 0.88, "yellow"),
        ),
    ),
    Category(
        "painting",
        "above",
        {"living_room": 1.5, "bedroom": 1.0, "dining_room": 1.0, "hallway": 0.5},
        ((0.6, 1.2), (0.04, 0.06), (0.5, 0.9)),
        _BRIGHT,
        (("box", 0, 1, 0, 0.5, 0, 1, "wood"), ("box", 0.07, 0.93, 0.5, 1, 0.08, 0.92, "main")),
        supports=("sofa", "bed", "sideboard", "fireplace", "dresser"),
    ),
    Category(
        "ottoman",
        "middle",
        {"living_room": 0.8, "bedroom": 0.3},
        ((0.5, 0.7), (0.5, 0.7), (0.4, 0.45)),
        _FABRIC,
        (("box", 0, 1, 0, 1, 0.12, 1, "main"), *_legs(0.12, 0.1, "dark")),
    ),
    Category(
        "side_table",
        "beside",
        {"living_room": 1.2},
        ((0.4, 0.55), (0.4, 0.55), (0.5, 0.6)),
        _WOODY,
        (("box", 0, 1, 0, 1, 0.9, 1, "main"), *_legs(0.9, 0.1)),
        supports=("sofa", "armchair"),
    ),
    Category(
        "speaker",
        "corner",
        {"living_room": 0.8, "gym": 0.3, "bedroom": 0.2},
        ((0.25, 0.35), (0.25, 0.35), (0.8, 1.1)),
        ("black", "brown", "white", "gray"),
        (
            ("box", 0, 1, 0, 1, 0, 1, "main"),
            ("cyly", 0.2, 0.8, 0.98, 1.0, 0.15, 0.45, "dark"),
            ("cyly", 0.3, 0.7, 0.98, 1.0, 0.6, 0.8, "dark"),
        ),
    ),
    # --- kitchen -------------------------------------------------------------------------------
    Category(
        "refrigerator",
        "wall",
        {"kitchen": 4.0, "garage": 0.3},
        ((0.7, 0.9), (0.65, 0.75), (1.7, 1.95)),
        _APPLIANCE + ("yellow",),
        (
            ("box", 0, 1, 0, 0.95, 0, 1, "main"),
            ("box", 0, 1, 0.95, 1, 0.62, 1, "main"),
            ("box", 0, 1, 0.95, 1, 0, 0.6, "main"),
            ("box", 0.85, 0.9, 1.0, 1.04, 0.65, 0.85, "metal"),
            ("box", 0.85, 0.9, 1.0, 1.04, 0.35, 0.55, "metal"),
        ),
    ),
    Category(
        "stove",
        "wall",
        {"kitchen": 4.0},
        ((0.6, 0.8), (0.6, 0.65), (0.88, 0.95)),
        _APPLIANCE,
        (
            ("box", 0, 1, 0, 1, 0, 0.95, "main"),
            ("box", 0, 1, 0, 1, 0.95, 1, "dark"),
            ("box", 0.1, 0.9, 0.98, 1.02, 0.15, 0.7, "glass"),
            *(
                ("cyl", x, x + 0.3, y, y + 0.3, 1, 1.02, "metal")
                for x in (0.1, 0.6)
                for y in (0.1, 0.55)
            ),
        ),
    ),
    Category(
        "kitchen_counter",
        "wall",
        {"kitchen": 4.0},
        ((1.4, 2.6), (0.6, 0.65), (0.88, 0.92)),
        _WOODY + ("blue", "green"),
        (
            ("box", 0, 1, 0, 0.95, 0, 0.95, "main"),
            ("box", 0, 1, 0, 1, 0.95, 1, "cream"),
            ("box", 0.02, 0.48, 0.95, 0.97, 0.08, 0.9, "main"),
            ("box", 0.52, 0.98, 0.95, 0.97, 0.08, 0.9, "main"),
            ("box", 0, 1, 0, 0.9, 0, 0.08, "dark"),
        ),
    ),
    Category(
        "microwave",
        "on",
        {"kitchen": 2.5},
        ((0.45, 0.55), (0.35, 0.4), (0.28, 0.32)),
        ("white", "black", "gray", "red"),
        (
            ("box", 0, 1, 0, 1, 0, 1, "main"),
            ("box", 0.05, 0.7, 0.98, 1.01, 0.15, 0.85, "screen"),
            ("box", 0.75, 0.95, 0.98, 1.01, 0.2, 0.8, "dark"),
        ),
        supports=("kitchen_counter",),
    ),
    Category(
        "kettle",
        "on",
        {"kitchen": 2.0},
        ((0.18, 0.24), (0.15, 0.2), (0.22, 0.28)),
        _APPLIANCE + ("green", "yellow", "orange"),
        (
            ("cyl", 0.1, 0.8, 0, 1, 0, 0.75, "main"),
            ("cone", 0.2, 0.7, 0.1, 0.9, 0.75, 1, "main"),
            ("box", 0.8, 1, 0.4, 0.6, 0.2, 0.8, "dark"),
        ),
        supports=("kitchen_counter", "stove"),
    ),
    Category(
        "dishwasher",
        "wall",
        {"kitchen": 1.5},
        ((0.58, 0.62), (0.58, 0.62), (0.82, 0.88)),
        ("white", "gray", "black"),
        (("box", 0, 1, 0, 1, 0, 1, "main"), ("box", 0.05, 0.95, 1.0, 1.02, 0.85, 0.9, "metal")),
    ),
    Category(
        "toaster",
        "on",
        {"kitchen": 1.5},
        ((0.25, 0.3), (0.15, 0.2), (0.18, 0.22)),
        _APPLIANCE + ("yellow",),
        (
            ("box", 0, 1, 0, 1, 0, 0.9, "main"),
            ("box", 0.15, 0.4, 0.3, 0.7, 0.9, 1, "dark"),
            ("box", 0.6, 0.85, 0.3, 0.7, 0.9, 1, "dark"),
        ),
        supports=("kitchen_counter",),
    ),
    Category(
        "range_hood",
        "above",
        {"kitchen": 2.0},
        ((0.6, 0.8), (0.45, 0.5), (0.5, 0.7)),
        ("gray", "black", "white", "red"),
        (("cone", 0, 1, 0, 1, 0, 0.35, "main"), ("box", 0.35, 0.65, 0, 0.4, 0.35, 1, "main")),
        supports=("stove",),
    ),
    Category(
        "coffee_machine",
        "on",
        {"kitchen": 1.5},
        ((0.25, 0.3), (0.3, 0.35), (0.35, 0.4)),
        ("black", "red", "gray", "white"),
        (
            ("box", 0, 1, 0, 0.5, 0, 1, "main"),
            ("box", 0, 1, 0, 1, 0, 0.12, "main"),
            ("box", 0, 1, 0, 1, 0.8, 1, "main"),
            ("cyl", 0.35, 0.65, 0.6, 0.9, 0.12, 0.32, "cream"),
        ),
        supports=("kitchen_counter",),
    ),
    Category(
        "trash_can",
        "corner",
        {"kitchen": 1.5, "bathroom": 0.5, "garage": 0.8},
        ((0.3, 0.4), (0.3, 0.4), (0.55, 0.7)),
        ("gray", "black", "blue", "green", "white"),
        (("cyl", 0.05, 0.95, 0.05, 0.95, 0, 0.92, "main"), ("cyl", 0, 1, 0, 1, 0.92, 1, "dark")),
    ),
    # --- dining room ---------------------------------------------------------------------------
    Category(
        "dining_table",
        "middle",
        {"dining_room": 5.0, "kitchen": 0.5},
        ((1.2, 1.8), (0.8, 1.0), (0.72, 0.78)),
        _WOODY,
        (("box", 0, 1, 0, 1, 0.94, 1, "main"), *_legs(0.94, 0.06)),
    ),
    Category(
        "chair",
        "beside",
        {"dining_room": 4.0, "kitchen": 0.6},
        ((0.42, 0.48), (0.42, 0.48), (0.85, 0.95)),
        _WOODY + ("red", "green", "blue"),
        (
            ("box", 0, 1, 0, 1, 0.47, 0.53, "main"),
            ("box", 0, 1, 0, 0.1, 0.53, 1, "main"),
            *_legs(0.47, 0.1),
        ),
        supports=("dining_table",),
        max_per_room=6,
    ),
    Category(
        "sideboard",
        "wall",
        {"dining_room": 2.0, "living_room": 0.5},
        ((1.2, 1.8), (0.4, 0.5), (0.75, 0.9)),
        _WOODY,
        (
            ("box", 0, 1, 0, 1, 0.12, 1, "main"),
            ("box", 0.03, 0.49, 0.98, 1.01, 0.18, 0.94, "main"),
            ("box", 0.51, 0.97, 0.98, 1.01, 0.18, 0.94, "main"),
            *_legs(0.12, 0.06, "dark"),
        ),
    ),
    Category(
        "chandelier",
        "above",
        {"dining_room": 2.5},
        ((0.6, 0.8), (0.6, 0.8), (0.6, 0.8)),
        ("yellow", "white", "gray", "black", "orange"),
        (
            ("cyl", 0.46, 0.54, 0.46, 0.54, 0.4, 1, "metal"),
            ("cone", 0.1, 0.9, 0.1, 0.9, 0.1, 0.45, "main"),
            ("sphere", 0.3, 0.7, 0.3, 0.7, 0, 0.25, "cream"),
        ),
        supports=("dining_table",),
        ceiling=True,
    ),
    Category(
        "fruit_bowl",
        "on",
        {"dining_room": 1.5, "kitchen": 0.5},
        ((0.28, 0.35), (0.28, 0.35), (0.12, 0.16)),
        ("white", "blue", "green", "brown", "red"),
        (
            ("cyl", 0.25, 0.75, 0.25, 0.75, 0, 0.25, "main"),
            ("cone", 0, 1, 0, 1, 0.25, 0.7, "main"),
            ("sphere", 0.2, 0.5, 0.3, 0.6, 0.5, 1, "orange"),
            ("sphere", 0.5, 0.8, 0.4, 0.7, 0.5, 1, "yellow"),
        ),
        supports=("dining_table", "kitchen_counter"),
    ),
    # --- bedroom -------------------------------------------------------------------------------
    Category(
        "bed",
        "wall",
        {"bedroom": 6.0},
        ((1.4, 1.8), (1.9, 2.1), (0.9, 1.1)),
        _FABRIC + ("white",),
        (
            ("box", 0, 1, 0, 1, 0, 0.25, "wood"),
            ("box", 0, 1, 0, 0.06, 0, 1, "wood"),
            ("box", 0.02, 0.98, 0.06, 1, 0.25, 0.5, "cream"),
            ("box", 0.02, 0.98, 0.3, 1, 0.5, 0.55, "main"),
            ("box", 0.1, 0.45, 0.08, 0.25, 0.5, 0.62, "cream"),
            ("box", 0.55, 0.9, 0.08, 0.25, 0.5, 0.62, "cream"),
        ),
    ),
    Category(
        "nightstand",
        "beside",
        {"bedroom": 3.0},
        ((0.4, 0.5), (0.38, 0.45), (0.5, 0.6)),
        _WOODY,
        (
            ("box", 0, 1, 0, 1, 0.1, 1, "main"),
            ("box", 0.1, 0.9, 0.98, 1.01, 0.55, 0.85, "wood"),
            *_legs(0.1, 0.1, "dark"),
        ),
        supports=("bed",),
    ),
    Category(
        "wardrobe",
        "wall",
        {"bedroom": 2.5},
        ((1.0, 1.6), (0.55, 0.62), (1.9, 2.2)),
        _WOODY,
        (
            ("box", 0, 1, 0, 1, 0, 1, "main"),
            ("box", 0.49, 0.51, 1.0, 1.01, 0.05, 0.95, "dark"),
            ("box", 0.44, 0.47, 1.0, 1.03, 0.45, 0.6, "metal"),
            ("box", 0.53, 0.56, 1.0, 1.03, 0.45, 0.6, "metal"),
        ),
    ),
    Category(
        "dresser",
        "wall",
        {"bedroom": 2.0},
        ((0.9, 1.3), (0.45, 0.5), (0.8, 0.95)),
        _WOODY + ("pink",),
        (
            ("box", 0, 1, 0, 1, 0.08, 1, "main"),
            *(("box", 0.05, 0.95, 0.98, 1.01, z, z + 0.25, "wood") for z in (0.15, 0.45, 0.72)),
            *_legs(0.08, 0.08, "dark"),
        ),
    ),
    Category(
        "desk",
        "wall",
        {"bedroom": 1.5, "living_room": 0.3},
        ((1.0, 1.4), (0.55, 0.7), (0.72, 0.76)),
        _WOODY,
        (
            ("box", 0, 1, 0, 1, 0.94, 1, "main"),
            ("box", 0, 0.35, 0.05, 0.95, 0, 0.94, "main"),
            *(
                ("box", x, x + 0.06, y, y + 0.06, 0, 0.94, "main")
                for x in (0.94,)
                for y in (0.0, 0.94)
            ),
        ),
    ),
    Category(
        "office_chair",
        "beside",
        {"bedroom": 1.2, "living_room": 0.2},
        ((0.5, 0.6), (0.5, 0.6), (0.95, 1.15)),
        ("black", "gray", "blue", "red"),
        (
            ("cyl", 0.1, 0.9, 0.1, 0.9, 0, 0.05, "dark"),
            ("cyl", 0.45, 0.55, 0.45, 0.55, 0.05, 0.42, "metal"),
            ("box", 0.05, 0.95, 0.05, 0.95, 0.42, 0.5, "main"),
            ("box", 0.1, 0.9, 0, 0.12, 0.5, 1, "main"),
        ),
        supports=("desk",),
    ),
    Category(
        "table_lamp",
        "on",
        {"bedroom": 2.0, "living_room": 0.8},
        ((0.25, 0.35), (0.25, 0.35), (0.4, 0.55)),
        ("white", "beige", "yellow", "red", "green", "blue"),
        (
            ("cyl", 0.3, 0.7, 0.3, 0.7, 0, 0.06, "dark"),
            ("cyl", 0.46, 0.54, 0.46, 0.54, 0.06, 0.55, "metal"),
            ("cone", 0, 1, 0, 1, 0.5, 1, "main"),
        ),
        supports=("nightstand", "desk", "side_table", "dresser"),
    ),
    Category(
        "mirror",
        "above",
        {"bathroom": 3.0, "bedroom": 0.8},
        ((0.5, 0.8), (0.03, 0.05), (0.6, 0.9)),
        ("white", "black", "brown", "gray", "beige"),
        (("box", 0, 1, 0, 0.6, 0, 1, "main"), ("box", 0.06, 0.94, 0.6, 1, 0.05, 0.95, "glass")),
        supports=("sink", "dresser"),
    ),
    Category(
        "computer",
        "on",
        {"bedroom": 1.5, "living_room": 0.2},
        ((0.45, 0.6), (0.18, 0.25), (0.4, 0.5)),
        ("black", "gray", "white"),
        (
            ("box", 0.35, 0.65, 0.2, 0.8, 0, 0.05, "main"),
            ("box", 0.45, 0.55, 0.3, 0.5, 0.05, 0.25, "main"),
            ("box", 0, 1, 0.3, 0.55, 0.25, 1, "main"),
            ("box", 0.04, 0.96, 0.55, 0.58, 0.3, 0.95, "screen"),
        ),
        supports=("desk",),
    ),
    # --- bathroom ------------------------------------------------------------------------------
    Category(
        "toilet",
        "wall",
        {"bathroom": 6.0},
        ((0.38, 0.45), (0.65, 0.75), (0.75, 0.85)),
        ("white", "beige", "gray", "black"),
        (
            ("box", 0, 1, 0, 0.3, 0.45, 1, "main"),
            ("cyl", 0.15, 0.85, 0.25, 0.95, 0, 0.45, "main"),
            ("cyl", 0.05, 0.95, 0.2, 1, 0.45, 0.52, "main"),
        ),
    ),
    Category(
        "bathtub",
        "wall",
        {"bathroom": 3.0},
        ((1.5, 1.8), (0.7, 0.8), (0.5, 0.6)),
        ("white", "beige", "pink", "blue", "gray"),
        (
            ("box", 0, 1, 0, 1, 0, 0.25, "main"),
            ("box", 0, 1, 0, 0.08, 0.25, 1, "main"),
            ("box", 0, 1, 0.92, 1, 0.25, 1, "main"),
            ("box", 0, 0.05, 0, 1, 0.25, 1, "main"),
            ("box", 0.95, 1, 0, 1, 0.25, 1, "main"),
            ("box", 0.05, 0.95, 0.08, 0.92, 0.25, 0.7, "water"),
        ),
    ),
    Category(
        "shower",
        "corner",
        {"bathroom": 2.0},
        ((0.85, 1.0), (0.85, 1.0), (2.0, 2.1)),
        ("white", "gray", "blue", "beige"),
        (
            ("box", 0, 1, 0, 1, 0, 0.06, "main"),
            ("box", 0, 0.03, 0, 1, 0.06, 1, "glass"),
            ("box", 0.97, 1, 0, 1, 0.06, 1, "glass"),
            ("box", 0, 1, 0.97, 1, 0.06, 1, "glass"),
            ("box", 0, 1, 0, 0.05, 0.06, 1, "main"),
            ("cyl", 0.4, 0.6, 0.05, 0.25, 0.9, 0.93, "metal"),
        ),
    ),
    Category(
        "sink",
        "wall",
        {"bathroom": 5.0},
        ((0.5, 0.7), (0.45, 0.55), (0.8, 0.9)),
        ("white", "beige", "gray", "black"),
        (
            ("cyl", 0.35, 0.65, 0.2, 0.5, 0, 0.8, "main"),
            ("box", 0, 1, 0, 1, 0.8, 1, "main"),
            ("box", 0.15, 0.85, 0.25, 0.85, 0.98, 1.001, "water"),
            ("cyl", 0.45, 0.55, 0.05, 0.15, 1, 1.15, "metal"),
        ),
    ),
    Category(
        "towel_rack",
        "wall",
        {"bathroom": 1.5},
        ((0.5, 0.7), (0.25, 0.3), (1.0, 1.2)),
        ("white", "blue", "red", "green", "pink", "yellow"),
        (
            ("box", 0, 0.06, 0, 0.3, 0, 1, "metal"),
            ("box", 0.94, 1, 0, 0.3, 0, 1, "metal"),
            ("box", 0.06, 0.94, 0.1, 0.9, 0.35, 0.9, "main"),
        ),
    ),
    Category(
        "washer",
        "wall",
        {"bathroom": 1.0, "garage": 1.0, "kitchen": 0.4},
        ((0.58, 0.62), (0.58, 0.65), (0.82, 0.88)),
        ("white", "gray", "black", "blue"),
        (
            ("box", 0, 1, 0, 1, 0, 1, "main"),
            ("cyly", 0.2, 0.8, 0.98, 1.02, 0.2, 0.75, "glass"),
            ("box", 0.05, 0.95, 0.98, 1.02, 0.85, 0.95, "dark"),
        ),
    ),
    Category(
        "dryer",
        "wall",
        {"garage": 0.6, "bathroom": 0.4},
        ((0.58, 0.62), (0.58, 0.65), (0.82, 0.88)),
        ("white", "gray", "black"),
        (
            ("box", 0, 1, 0, 1, 0, 1, "main"),
            ("cyly", 0.25, 0.75, 0.98, 1.02, 0.25, 0.7, "dark"),
            ("box", 0.05, 0.95, 0.98, 1.02, 0.85, 0.95, "metal"),
        ),
    ),
    # --- garage --------------------------------------------------------------------------------
    Category(
        "car",
        "middle",
        {"garage": 8.0},
        ((4.0, 4.6), (1.75, 1.9), (1.4, 1.55)),
        _ALL,
        (
            ("box", 0, 1, 0.12, 0.88, 0.18, 0.55, "main"),
            ("box", 0.05, 0.95, 0.08, 0.92, 0.22, 0.5, "main"),
            ("box", 0.25, 0.75, 0.18, 0.82, 0.55, 0.95, "main"),
            ("box", 0.27, 0.73, 0.15, 0.85, 0.6, 0.9, "glass"),
            *(
                ("cyly", x, x + 0.17, y, y + 0.12, 0, 0.4, "tire")
                for x in (0.1, 0.73)
                for y in (0.04, 0.84)
            ),
        ),
    ),
    Category(
        "bicycle",
        "wall",
        {"garage": 2.0, "balcony": 0.3, "hallway": 0.2},
        ((1.6, 1.8), (0.45, 0.55), (0.95, 1.05)),
        _BRIGHT,
        (
            ("cyly", 0, 0.4, 0.45, 0.55, 0, 0.7, "tire"),
            ("cyly", 0.6, 1, 0.45, 0.55, 0, 0.7, "tire"),
            ("box", 0.2, 0.8, 0.46, 0.54, 0.32, 0.4, "main"),
            ("box", 0.45, 0.52, 0.46, 0.54, 0.35, 0.85, "main"),
            ("box", 0.2, 0.55, 0.46, 0.54, 0.6, 0.66, "main"),
            ("box", 0.4, 0.55, 0.4, 0.6, 0.85, 0.92, "dark"),
            ("box", 0.72, 0.78, 0.1, 0.9, 0.92, 1, "dark"),
        ),
    ),
    Category(
        "tool_cabinet",
        "wall",
        {"garage": 2.0},
        ((0.7, 1.0), (0.45, 0.55), (1.0, 1.3)),
        ("red", "blue", "gray", "black", "green"),
        (
            ("box", 0, 1, 0, 1, 0.08, 1, "main"),
            *(
                ("box", 0.05, 0.95, 0.98, 1.01, z, z + 0.14, "metal")
                for z in (0.15, 0.35, 0.55, 0.75)
            ),
            *(("cyly", x, x + 0.1, 0.05, 0.95, 0, 0.08, "tire") for x in (0.05, 0.85)),
        ),
    ),
    Category(
        "workbench",
        "wall",
        {"garage": 2.0},
        ((1.4, 2.0), (0.6, 0.75), (0.85, 0.95)),
        ("brown", "gray", "beige", "green"),
        (
            ("box", 0, 1, 0, 1, 0.93, 1, "wood"),
            *_legs(0.93, 0.06, "main"),
            ("box", 0.05, 0.95, 0.05, 0.95, 0.2, 0.24, "main"),
        ),
    ),
    Category(
        "shelving_unit",
        "wall",
        {"garage": 1.5, "kitchen": 0.3},
        ((0.9, 1.5), (0.4, 0.5), (1.6, 1.9)),
        ("gray", "black", "white", "blue"),
        (
            *_legs(1.0, 0.05, "main"),
            *(("box", 0, 1, 0, 1, z, z + 0.03, "main") for z in (0.05, 0.35, 0.65, 0.97)),
            ("box", 0.1, 0.45, 0.1, 0.8, 0.08, 0.3, "brown"),
            ("box", 0.55, 0.9, 0.1, 0.8, 0.38, 0.58, "orange"),
        ),
    ),
    Category(
        "lawn_mower",
        "corner",
        {"garage": 2.0},
        ((0.5, 0.6), (0.9, 1.1), (0.9, 1.0)),
        ("red", "green", "orange", "yellow"),
        (
            ("box", 0.05, 0.95, 0.45, 1, 0.12, 0.4, "main"),
            ("box", 0.1, 0.9, 0, 0.06, 0.4, 1, "dark"),
            ("box", 0.15, 0.85, 0.05, 0.5, 0.85, 0.92, "dark"),
            *(
                ("cylx", x, x + 0.1, y, y + 0.2, 0, 0.22, "tire")
                for x in (0.0, 0.9)
                for y in (0.45, 0.8)
            ),
        ),
    ),
    # --- gym -----------------------------------------------------------------------------------
    Category(
        "treadmill",
        "wall",
        {"gym": 4.0},
        ((0.75, 0.85), (1.7, 1.9), (1.3, 1.45)),
        ("black", "gray", "blue", "red"),
        (
            ("box", 0, 1, 0, 1, 0, 0.15, "main"),
            ("box", 0.1, 0.9, 0.05, 0.85, 0.15, 0.17, "dark"),
            ("box", 0, 0.05, 0.82, 0.88, 0.15, 0.75, "metal"),
            ("box", 0.95, 1, 0.82, 0.88, 0.15, 0.75, "metal"),
            ("box", 0, 1, 0.85, 1, 0.75, 1, "main"),
        ),
    ),
    Category(
        "exercise_bike",
        "middle",
        {"gym": 3.0, "bedroom": 0.1},
        ((0.5, 0.6), (1.0, 1.2), (1.1, 1.3)),
        ("black", "gray", "red", "blue", "white"),
        (
            ("box", 0.1, 0.9, 0, 1, 0, 0.06, "dark"),
            ("cylx", 0.35, 0.65, 0.6, 0.95, 0.06, 0.4, "main"),
            ("box", 0.4, 0.6, 0.3, 0.7, 0.06, 0.65, "main"),
            ("box", 0.3, 0.7, 0.2, 0.45, 0.65, 0.72, "dark"),
            ("box", 0.45, 0.55, 0.75, 0.85, 0.35, 0.9, "main"),
            ("box", 0.1, 0.9, 0.8, 0.9, 0.9, 1, "dark"),
        ),
    ),
    Category(
        "weight_bench",
        "middle",
        {"gym": 3.0},
        ((0.5, 0.65), (1.3, 1.6), (0.45, 0.55)),
        ("black", "red", "blue", "gray"),
        (
            ("box", 0.1, 0.9, 0, 1, 0.75, 1, "main"),
            ("box", 0.4, 0.6, 0.05, 0.95, 0.25, 0.75, "metal"),
            ("box", 0, 1, 0, 0.1, 0, 0.25, "metal"),
            ("box", 0, 1, 0.9, 1, 0, 0.25, "metal"),
        ),
    ),
    Category(
        "dumbbell_rack",
        "wall",
        {"gym": 2.5},
        ((0.9, 1.3), (0.45, 0.6), (0.75, 0.9)),
        ("black", "gray", "red", "blue"),
        (
            *_legs(1.0, 0.06, "metal"),
            ("box", 0, 1, 0, 1, 0.45, 0.5, "metal"),
            ("box", 0, 1, 0, 1, 0.9, 0.95, "metal"),
            *(("cylx", 0.05, 0.95, y, y + 0.2, 0.5, 0.7, "main") for y in (0.1, 0.6)),
            *(("cylx", 0.05, 0.95, y, y + 0.25, 0.95, 1, "main") for y in (0.1, 0.6)),
        ),
    ),
    Category(
        "rowing_machine",
        "middle",
        {"gym": 2.0},
        ((0.5, 0.6), (2.0, 2.3), (0.5, 0.6)),
        ("black", "gray", "blue", "brown"),
        (
            ("box", 0.4, 0.6, 0, 1, 0.25, 0.35, "metal"),
            ("box", 0.3, 0.7, 0.3, 0.45, 0.35, 0.5, "main"),
            ("cylx", 0.1, 0.9, 0.8, 1, 0.1, 1, "main"),
            ("box", 0.2, 0.8, 0, 0.05, 0, 0.25, "dark"),
            ("box", 0.2, 0.8, 0.9, 0.95, 0, 0.2, "dark"),
        ),
    ),
    Category(
        "punching_bag",
        "corner",
        {"gym": 2.0, "garage": 0.2},
        ((0.4, 0.5), (0.4, 0.5), (1.6, 1.8)),
        ("red", "black", "blue", "brown"),
        (
            ("cyl", 0.1, 0.9, 0.1, 0.9, 0, 0.02, "dark"),
            ("cyl", 0.46, 0.54, 0.46, 0.54, 0.02, 0.3, "metal"),
            ("cyl", 0, 1, 0, 1, 0.3, 0.95, "main"),
            ("cyl", 0.4, 0.6, 0.4, 0.6, 0.95, 1, "metal"),
        ),
    ),
    Category(
        "exercise_ball",
        "corner",
        {"gym": 2.0, "bedroom": 0.1},
        ((0.55, 0.65), (0.55, 0.65), (0.55, 0.65)),
        ("blue", "red", "purple", "pink", "green", "gray"),
        (
            ("sphere", 0, 1, 0, 1, 0, 1, "main"),
            ("cyl", 0.45, 0.55, 0.45, 0.55, 0.97, 1.01, "main"),
            ("cyly", 0.42, 0.58, 0.96, 1.0, 0.42, 0.58, "dark"),
        ),
    ),
    # --- balcony -------------------------------------------------------------------------------
    Category(
        "grill",
        "wall",
        {"balcony": 2.5, "garage": 0.3},
        ((0.9, 1.2), (0.5, 0.6), (1.0, 1.15)),
        ("black", "red", "gray", "green"),
        (
            *_legs(0.8, 0.06, "metal"),
            ("box", 0, 1, 0, 1, 0.3, 0.34, "metal"),
            ("box", 0.05, 0.95, 0.05, 0.95, 0.6, 0.82, "main"),
            ("cylx", 0.05, 0.95, 0.05, 0.95, 0.75, 1, "main"),
        ),
    ),
    Category(
        "patio_table",
        "middle",
        {"balcony": 3.0},
        ((0.7, 0.9), (0.7, 0.9), (0.7, 0.75)),
        ("white", "green", "black", "brown", "gray"),
        (
            ("cyl", 0, 1, 0, 1, 0.94, 1, "main"),
            ("cyl", 0.45, 0.55, 0.45, 0.55, 0.06, 0.94, "main"),
            ("cyl", 0.2, 0.8, 0.2, 0.8, 0, 0.06, "main"),
        ),
    ),
    Category(
        "patio_chair",
        "beside",
        {"balcony": 3.0},
        ((0.5, 0.55), (0.5, 0.55), (0.85, 0.9)),
        ("white", "green", "black", "brown", "blue"),
        (
            ("box", 0, 1, 0, 1, 0.44, 0.5, "main"),
            ("box", 0, 1, 0, 0.08, 0.5, 1, "main"),
            *_legs(0.44, 0.08),
        ),
        supports=("patio_table",),
        max_per_room=2,
    ),
    # --- hallway -------------------------------------------------------------------------------
    Category(
        "shoe_rack",
        "wall",
        {"hallway": 2.0, "bedroom": 0.2},
        ((0.7, 1.0), (0.3, 0.35), (0.45, 0.6)),
        _WOODY,
        (
            ("box", 0, 0.05, 0, 1, 0, 1, "main"),
            ("box", 0.95, 1, 0, 1, 0, 1, "main"),
            *(("box", 0, 1, 0, 1, z, z + 0.06, "main") for z in (0.05, 0.5, 0.94)),
            ("box", 0.1, 0.4, 0.2, 0.9, 0.11, 0.3, "red"),
            ("box", 0.55, 0.85, 0.2, 0.9, 0.56, 0.75, "dark"),
        ),
    ),
    Category(
        "coat_rack",
        "corner",
        {"hallway": 1.5, "bedroom": 0.2},
        ((0.45, 0.55), (0.45, 0.55), (1.7, 1.85)),
        ("brown", "black", "white", "gray"),
        (
            ("cyl", 0.1, 0.9, 0.1, 0.9, 0, 0.03, "main"),
            ("cyl", 0.45, 0.55, 0.45, 0.55, 0.03, 1, "main"),
            ("box", 0.15, 0.85, 0.46, 0.54, 0.88, 0.91, "main"),
            ("box", 0.46, 0.54, 0.15, 0.85, 0.83, 0.86, "main"),
            ("box", 0.15, 0.5, 0.3, 0.7, 0.45, 0.85, "blue"),
        ),
    ),
    Category(
        "clock",
        "above",
        {"hallway": 0.6, "kitchen": 1.0, "living_room": 0.5},
        ((0.3, 0.4), (0.04, 0.06), (0.3, 0.4)),
        ("white", "black", "brown", "red", "blue"),
        (
            ("cyly", 0, 1, 0, 0.6, 0, 1, "main"),
            ("cyly", 0.1, 0.9, 0.6, 1, 0.1, 0.9, "cream"),
            ("box", 0.48, 0.52, 0.95, 1.05, 0.5, 0.85, "dark"),
        ),
        supports=("kitchen_counter", "shoe_rack", "sideboard", "fireplace"),
    ),
)

CATEGORY: dict[str, Category] = {c.name: c for c in CATEGORIES}

# Semantic category ids: 0 is "nothing", then structure, then object categories.
SEMANTIC_NAMES: tuple[str, ...] = ("none", *STRUCTURE, *(c.name for c in CATEGORIES))
SEMANTIC_ID: dict[str, int] = {n: i for i, n in enumerate(SEMANTIC_NAMES)}

# Objects each room type must try to have, placed first (a kitchen has a refrigerator...).
ANCHORS: dict[str, tuple[str, ...]] = {
    "living_room": ("sofa",),
    "kitchen": ("refrigerator", "stove", "kitchen_counter"),
    "dining_room": ("dining_table",),
    "bedroom": ("bed",),
    "bathroom": ("toilet", "sink"),
    "garage": ("car",),
    "gym": ("treadmill",),
    "balcony": ("patio_table",),
    "hallway": (),
}

# How many objects to try to place per room type, (min, max), anchors included.
OBJECTS_PER_ROOM: dict[str, tuple[int, int]] = {
    "living_room": (4, 8),
    "kitchen": (4, 7),
    "dining_room": (3, 7),
    "bedroom": (3, 6),
    "bathroom": (2, 4),
    "garage": (2, 5),
    "gym": (2, 5),
    "balcony": (1, 3),
    "hallway": (0, 2),
}
