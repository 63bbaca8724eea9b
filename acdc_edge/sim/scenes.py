"""Procedural indoor scenes for the simulated D435i, and simple test scenes.

World frame: z up, metres. A :class:`Scene` is a list of primitives, the ambient IR
light level (0..1: 0 = dark room, the dots dominate; 0.6 = bright room, the dots lose
contrast), the direction of that light, and the box the camera may move in.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from acdc_edge.sim import materials as mat
from acdc_edge.sim.materials import Material
from acdc_edge.sim.primitives import Box, Cylinder, Opening, Plane, Room, Sphere

SCENE_KINDS = ("room", "wall", "textured_wall")


@dataclass
class Scene:
    """What the simulated camera looks at.

    Attributes:
        primitives: Room, Box, Cylinder, Sphere, Plane objects (see primitives.py).
        ambient: ambient IR irradiance, relative to the projector's at 1 m (0..1).
        light_dir: (3,) unit vector towards the dominant ambient light, world frame.
        free_lo, free_hi: (3,) corners of the box the camera's trajectory stays in.
        name: a label.
    """

    primitives: list
    ambient: float = 0.3
    light_dir: np.ndarray = field(default_factory=lambda: np.array([0.3, 0.2, 0.93]))
    free_lo: np.ndarray = field(default_factory=lambda: np.array([-0.5, -0.5, 1.0]))
    free_hi: np.ndarray = field(default_factory=lambda: np.array([0.5, 0.5, 1.6]))
    name: str = "scene"

    def __post_init__(self) -> None:
        if not 0.0 <= self.ambient <= 2.0:
            raise ValueError(f"ambient must be in [0, 2], got {self.ambient}")
        ld = np.asarray(self.light_dir, dtype=np.float64)
        self.light_dir = ld / np.linalg.norm(ld)
        self.free_lo = np.asarray(self.free_lo, dtype=np.float64)
        self.free_hi = np.asarray(self.free_hi, dtype=np.float64)


def _vary(rng: np.random.Generator, m: Material, albedo: tuple[float, float]) -> Material:
    """A copy of ``m`` with a random albedo in ``albedo`` and a random texture offset."""
    return dataclasses.replace(
        m,
        albedo=float(rng.uniform(*albedo)),
        offset=(float(rng.uniform(0, 512)), float(rng.uniform(0, 512))),
    )


def _wall_material(rng: np.random.Generator) -> Material:
    """Most walls are large textureless matte surfaces; some are textured or dark."""
    r = rng.random()
    if r < 0.7:
        return _vary(rng, mat.WHITE_WALL, (0.5, 0.85))
    if r < 0.9:
        return _vary(rng, mat.TEXTURED, (0.35, 0.65))
    return _vary(rng, mat.DARK, (0.03, 0.06))


def _object_material(rng: np.random.Generator) -> Material:
    r = rng.random()
    if r < 0.35:
        return _vary(rng, mat.TEXTURED, (0.3, 0.7))
    if r < 0.55:
        return _vary(rng, mat.WOOD, (0.3, 0.6))
    if r < 0.7:
        return _vary(rng, mat.WHITE_WALL, (0.5, 0.85))  # textureless furniture
    if r < 0.85:
        return _vary(rng, mat.DARK, (0.02, 0.05))
    return _vary(rng, mat.SHINY, (0.05, 0.12))


def _doors(rng: np.random.Generator, size: np.ndarray) -> tuple[Opening, ...]:
    """One or two openings (doors or windows) to far space in the walls."""
    out = []
    for _ in range(int(rng.integers(1, 3))):
        axis = int(rng.integers(0, 2))
        side = int(rng.integers(0, 2))
        along = size[1 - axis]
        width = float(rng.uniform(0.9, 1.6))
        a0 = float(rng.uniform(0.3, along - width - 0.3))
        if rng.random() < 0.7:
            z0, z1 = 0.0, float(rng.uniform(2.0, 2.2))  # door
        else:
            z0, z1 = float(rng.uniform(0.8, 1.0)), float(rng.uniform(1.8, 2.1))  # window
        out.append(Opening(axis, side, a0, a0 + width, z0, z1))
    return tuple(out)


def _spot_near_wall(
    rng: np.random.Generator, size: np.ndarray, depth: float, band: float = 1.15
) -> tuple[float, float]:
    """(x, y) of an object centre in the band along a random wall, ``depth`` m deep."""
    side = int(rng.integers(0, 4))
    gap = float(rng.uniform(0.02, max(band - depth, 0.03)))
    if side < 2:  # along a wall of constant x
        x = gap + depth / 2 if side == 0 else size[0] - gap - depth / 2
        y = float(rng.uniform(0.4, size[1] - 0.4))
    else:
        y = gap + depth / 2 if side == 2 else size[1] - gap - depth / 2
        x = float(rng.uniform(0.4, size[0] - 0.4))
    return x, y


def _table(rng, size) -> list:
    w, d = float(rng.uniform(0.8, 1.4)), float(rng.uniform(0.5, 0.8))
    h = float(rng.uniform(0.7, 0.78))
    x, y = _spot_near_wall(rng, size, max(w, d))
    yaw = float(rng.uniform(-0.3, 0.3))
    top_m, leg_m = _object_material(rng), _object_material(rng)
    parts: list = [Box([x, y, h - 0.015], [w / 2, d / 2, 0.015], top_m, yaw)]
    c, s = np.cos(yaw), np.sin(yaw)
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = sx * (w / 2 - 0.05), sy * (d / 2 - 0.05)
            parts.append(
                Cylinder(x + c * lx - s * ly, y + s * lx + c * ly, 0.02, 0.0, h - 0.03, leg_m)
            )
    return parts


def _cabinet(rng, size) -> list:
    w, d = float(rng.uniform(0.4, 1.0)), float(rng.uniform(0.35, 0.6))
    h = float(rng.uniform(0.8, 2.0))
    x, y = _spot_near_wall(rng, size, max(w, d))
    return [
        Box(
            [x, y, h / 2],
            [w / 2, d / 2, h / 2],
            _object_material(rng),
            float(rng.uniform(-0.2, 0.2)),
        )
    ]


def _shelf(rng, size) -> list:
    """A shelf: two side boards and thin planks (thin structures)."""
    w, d, h = float(rng.uniform(0.6, 1.2)), 0.35, float(rng.uniform(1.2, 2.0))
    x, y = _spot_near_wall(rng, size, max(w, d))
    m = _object_material(rng)
    parts: list = [
        Box([x - w / 2, y, h / 2], [0.01, d / 2, h / 2], m),
        Box([x + w / 2, y, h / 2], [0.01, d / 2, h / 2], m),
    ]
    for z in np.linspace(0.1, h - 0.02, int(rng.integers(3, 6))):
        parts.append(Box([x, y, z], [w / 2, d / 2, 0.01], m))
    return parts


def _pole(rng, size, height) -> list:
    x, y = _spot_near_wall(rng, size, 0.1)
    return [Cylinder(x, y, float(rng.uniform(0.015, 0.05)), 0.0, height, _object_material(rng))]


def _bin(rng, size) -> list:
    r = float(rng.uniform(0.12, 0.3))
    x, y = _spot_near_wall(rng, size, 2 * r)
    return [Cylinder(x, y, r, 0.0, float(rng.uniform(0.3, 0.9)), _object_material(rng))]


def _ball(rng, size) -> list:
    r = float(rng.uniform(0.08, 0.3))
    x, y = _spot_near_wall(rng, size, 2 * r)
    return [Sphere([x, y, r], r, _object_material(rng))]


def _steps(rng, size) -> list:
    """Two to four steps: stacked boxes of decreasing depth."""
    n = int(rng.integers(2, 5))
    w, tread, rise = float(rng.uniform(0.6, 1.0)), 0.28, float(rng.uniform(0.15, 0.19))
    x, y = _spot_near_wall(rng, size, 0.3)
    m = _object_material(rng)
    return [
        Box([x, y, rise * (k + 0.5)], [w / 2, tread * (n - k) / 2, rise / 2], m) for k in range(n)
    ]


def _poster(rng, size, height) -> list:
    """A textured poster on a wall: a 5 mm thin box."""
    w, h = float(rng.uniform(0.4, 1.0)), float(rng.uniform(0.4, 0.9))
    zc = float(rng.uniform(1.0, min(height - 0.5, 1.9)))
    side = int(rng.integers(0, 4))
    m = _vary(rng, mat.POSTER, (0.35, 0.7))
    if side < 2:
        x = 0.0025 if side == 0 else size[0] - 0.0025
        y = float(rng.uniform(w, size[1] - w))
        return [Box([x, y, zc], [0.0025, w / 2, h / 2], m)]
    y = 0.0025 if side == 2 else size[1] - 0.0025
    x = float(rng.uniform(w, size[0] - w))
    return [Box([x, y, zc], [w / 2, 0.0025, h / 2], m)]


def random_room(rng: np.random.Generator, name: str = "room") -> Scene:
    """A procedural room: walls, floor, ceiling, openings to far space, furniture.

    The furniture stands in a 1.15 m band along the walls; the camera stays 1.35 m
    from the walls (``free_lo``/``free_hi``), so it never flies through an object.
    """
    size = np.array([rng.uniform(4.5, 8.0), rng.uniform(4.5, 8.0), rng.uniform(2.5, 3.2)])
    floor = _vary(rng, mat.WOOD if rng.random() < 0.6 else mat.TEXTURED, (0.25, 0.5))
    ceiling = _vary(rng, mat.WHITE_WALL, (0.6, 0.85))
    walls = [_wall_material(rng) for _ in range(4)]
    room = Room(
        lo=np.zeros(3),
        hi=size,
        materials=(walls[0], walls[1], walls[2], walls[3], floor, ceiling),
        openings=_doors(rng, size),
        far=float(rng.uniform(15.0, 25.0)),
    )
    prims: list = [room]
    makers = [_table, _cabinet, _shelf, _bin, _ball, _steps]
    for _ in range(int(rng.integers(5, 11))):
        prims += makers[int(rng.integers(0, len(makers)))](rng, size)
    for _ in range(int(rng.integers(1, 3))):
        prims += _pole(rng, size, float(size[2]))
    for _ in range(int(rng.integers(1, 4))):
        prims += _poster(rng, size, float(size[2]))
    light = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 1.0])
    margin = 1.35
    return Scene(
        primitives=prims,
        ambient=float(rng.uniform(0.08, 0.6)),
        light_dir=light,
        free_lo=np.array([margin, margin, 0.3]),
        free_hi=np.array([size[0] - margin, size[1] - margin, size[2] - 0.5]),
        name=name,
    )


def wall_scene(distance: float, material: Material | None = None, ambient: float = 0.3) -> Scene:
    """A single infinite wall at x = ``distance`` m, facing a camera at the origin looking
    along +x (see :func:`acdc_edge.sim.trajectory.level_pose`)."""
    if distance <= 0:
        raise ValueError(f"distance must be > 0 m, got {distance}")
    m = material if material is not None else mat.WHITE_WALL
    return Scene(
        primitives=[Plane([distance, 0.0, 0.0], [-1.0, 0.0, 0.0], m)],
        ambient=ambient,
        light_dir=np.array([-1.0, 0.2, 0.5]),
        free_lo=np.zeros(3),
        free_hi=np.zeros(3),
        name="wall",
    )


def make_scene(kind: str, rng: np.random.Generator) -> Scene:
    """A scene of ``kind`` (one of SCENE_KINDS) drawn from ``rng``."""
    if kind == "room":
        return random_room(rng)
    if kind == "wall":
        return wall_scene(1.5)
    if kind == "textured_wall":
        return wall_scene(1.0, mat.TEXTURED)
    raise ValueError(f"scene must be one of {SCENE_KINDS} or a Scene, got {kind!r}")
