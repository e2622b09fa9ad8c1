"""Built-in scenes with known answers or a known look: analytic pairs, closed boxes, a Cornell box.

Used by the tests, the benchmarks and the demo bake, so every caller sees the same geometry.
All quads are listed counter-clockwise seen from their front (lit) side.
"""
from __future__ import annotations

import numpy as np

from .scene import Scene, Surface


def quad_surface(
    name: str,
    corners: np.ndarray,
    reflectance: float | tuple = 0.0,
    emission: float | tuple = 0.0,
    spacing: float | None = None,
) -> Surface:
    """One quad patch; with `spacing`, a hand-made lightmap whose texels tile the quad exactly
    (texel centres strictly inside), which analytic tests use to isolate the kernel from the atlas."""
    corners = np.asarray(corners, dtype=np.float64)
    uv = None
    size = None
    if spacing is not None:
        width = max(1, int(round(np.linalg.norm(corners[1] - corners[0]) / spacing)))
        height = max(1, int(round(np.linalg.norm(corners[3] - corners[0]) / spacing)))
        uv = np.array([[[0, 0], [1, 0], [1, 1], [0, 1]]], dtype=np.float64)
        size = (width, height)
    return Surface(
        name=name,
        positions=corners,
        patch_corners=np.array([[0, 1, 2, 3]]),
        reflectance=np.broadcast_to(np.asarray(reflectance, dtype=np.float64), (3,)),
        emission=np.broadcast_to(np.asarray(emission, dtype=np.float64), (3,)),
        lightmap_uv=uv,
        lightmap_size=size,
    )


def box_faces(low, high, inward: bool = True) -> list[np.ndarray]:
    """The six faces of an axis-aligned box as (4, 3) corner arrays, facing in or out.
    Order: -x, +x, -y, +y, -z (floor), +z (ceiling)."""
    (x0, y0, z0), (x1, y1, z1) = low, high
    outward = [
        [[x0, y0, z0], [x0, y0, z1], [x0, y1, z1], [x0, y1, z0]],  # -x
        [[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]],  # +x
        [[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]],  # -y
        [[x0, y1, z0], [x0, y1, z1], [x1, y1, z1], [x1, y1, z0]],  # +y
        [[x0, y0, z0], [x0, y1, z0], [x1, y1, z0], [x1, y0, z0]],  # -z
        [[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]],  # +z
    ]
    faces = [np.array(f, dtype=np.float64) for f in outward]
    return [f[::-1].copy() for f in faces] if inward else faces


def parallel_squares(separation: float = 1.0, spacing: float = 1 / 32, emission: float = 1.0, reflectance: float = 0.5) -> Scene:
    """Emitting unit square at z = 0 facing up, receiving unit square at z = separation facing down."""
    emitter = quad_surface("emitter", [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], 0.0, emission, spacing)
    receiver = quad_surface(
        "receiver", [[0, 0, separation], [0, 1, separation], [1, 1, separation], [1, 0, separation]], reflectance, 0.0, spacing
    )
    return Scene([emitter, receiver])


def perpendicular_squares(spacing: float = 1 / 32, emission: float = 1.0, reflectance: float = 0.5) -> Scene:
    """Emitting unit square in z = 0 facing up, receiving unit square in x = 0 facing +x, sharing the
    edge along y."""
    emitter = quad_surface("emitter", [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], 0.0, emission, spacing)
    receiver = quad_surface("receiver", [[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]], reflectance, 0.0, spacing)
    return Scene([emitter, receiver])


def furnace_cube(reflectance: float = 0.5, emission: float = 1.0, spacing: float = 1 / 8, size: float = 1.0, origin=(0, 0, 0), exact_uv: bool = True) -> Scene:
    """Closed cube, every face emitting and reflecting alike: B = E / (1 - rho) everywhere."""
    origin = np.asarray(origin, dtype=np.float64)
    faces = box_faces(origin, origin + size, inward=True)
    return Scene([
        quad_surface(f"face{k}", f, reflectance, emission, spacing if exact_uv else None) for k, f in enumerate(faces)
    ])


# The Cornell box's blocks: name -> (low, high) corners, standing on the floor (z = 0).
CORNELL_BLOCKS = {"tall block": ((-0.65, -0.1, 0.0), (-0.05, 0.55, 1.2)), "short block": ((0.1, -0.6, 0.0), (0.7, 0.0, 0.6))}


def cornell_box(scale: float = 1.0) -> Scene:
    """A Cornell-like box, 2 units on a side, open at the front (-y): red left wall, green right wall,
    white floor, ceiling and back, a ceiling light, a tall and a short block on the floor."""
    s = scale
    white, red, green = (0.73, 0.73, 0.73), (0.63, 0.065, 0.05), (0.14, 0.45, 0.09)
    faces = box_faces((-1, -1, 0), (1, 1, 2), inward=True)
    left, right, _front, back, floor, _ceiling = faces  # the ceiling is rebuilt around the light
    polys, refl, emit = [], [], []

    def add(corners, rho, e=(0, 0, 0)):
        polys.append(np.asarray(corners) * s)
        refl.append(rho)
        emit.append(e)

    add(left, red)
    add(right, green)
    add(back, white)
    add(floor, white)
    # Ceiling with a square hole for the light: four quads around it, the light slightly below.
    ring, light = ceiling_with_light((-1, -1), (1, 1), 2.0, (0, 0), 0.25)
    for quad in ring:
        add(quad, white)
    add(light, (0.78, 0.78, 0.78), (40.0, 34.0, 26.0))
    surfaces = [_polygon_soup("room", polys, refl, emit)]
    for name, (low, high) in CORNELL_BLOCKS.items():
        block = [f for k, f in enumerate(box_faces(low, high, inward=False)) if k != 4]  # no bottom face
        surfaces.append(_polygon_soup(name, [f * s for f in block], [white] * len(block), [(0, 0, 0)] * len(block)))
    return Scene(surfaces)


def doorway_rooms(scale: float = 1.0) -> Scene:
    """Two rooms side by side, each 1.75 x 2 x 1.8, separated by a solid wall 0.1 thick (x from -0.05
    to 0.05) with a door 0.8 wide and 1.4 high in its middle, its reveal (floor, sides, lintel)
    modelled. Only the left room (x < 0) has a light, a ceiling panel; the right room is lit through
    the doorway alone. The left room's end wall is red, so colour bleeds through the door; the rest
    is white, the floors light grey. One closed enclosure, about 40 m^2."""
    white, grey, red = (0.73, 0.73, 0.73), (0.6, 0.6, 0.6), (0.63, 0.065, 0.05)
    half_wall, depth, height = 0.05, 1.8, 1.8
    door, door_height = (-0.4, 0.4), 1.4
    quads = []
    for side in (-1, 1):  # -1: the lit room, x in [-1.8, -0.05]; +1: the dark room, x in [0.05, 1.8]
        x_wall, x_end = side * half_wall, side * depth
        low, high = (min(x_wall, x_end), -1, 0), (max(x_wall, x_end), 1, height)
        left, right, near, far, floor, ceiling = box_faces(low, high, inward=True)
        end_wall = left if side < 0 else right  # the dividing wall's face is built below, with the door
        quads += [(end_wall, red if side < 0 else white), (near, white), (far, white), (floor, grey)]
        if side < 0:
            centre = (0.5 * (low[0] + high[0]), 0.0)
            ring, light = ceiling_with_light(low[:2], high[:2], height, centre, 0.25)
            quads += [(quad, white) for quad in ring] + [(light, (0.78, 0.78, 0.78), (40.0, 34.0, 26.0))]
        else:
            quads.append((ceiling, white))
        quads += [(quad, white) for quad in _wall_with_opening(x_wall, (-1, 1), height, door, door_height, facing=side)]
    # The door's reveal through the wall: its floor, two sides and lintel (the two open ends left out).
    reveal = box_faces((-half_wall, door[0], 0.0), (half_wall, door[1], door_height), inward=True)
    quads += [(reveal[2], white), (reveal[3], white), (reveal[4], grey), (reveal[5], white)]
    polys = [np.asarray(quad) * scale for quad, *_ in quads]
    return Scene([_polygon_soup("rooms", polys, [q[1] for q in quads], [q[2] if len(q) > 2 else (0, 0, 0) for q in quads])])


# An open-plan office's workstation: name -> ((x0, y0, z0), (x1, y1, z1)) of each box relative to
# the workstation's corner, and its reflectance. Four boxes per workstation, none touching another.
WORKSTATION = {
    "desks": (((0.2, 0.9, 0.0), (1.6, 1.6, 0.74)), (0.55, 0.4, 0.25)),
    "partitions": (((0.2, 1.65, 0.0), (1.6, 1.7, 1.2)), (0.3, 0.4, 0.6)),
    "pedestals": (((1.62, 0.95, 0.0), (1.92, 1.45, 0.6)), (0.5, 0.5, 0.5)),
    "chairs": (((0.65, 0.2, 0.0), (1.15, 0.7, 0.45)), (0.1, 0.1, 0.12)),
}


def office(columns: int = 10, rows: int = 5) -> Scene:
    """An open-plan office 20 x 15 x 3 lit by ceiling panels: columns x rows workstations (desk,
    partition, drawer pedestal, chair: four boxes standing on the floor, no bottom face, so 200
    boxes by default) on a 1.95 x 3 grid. White walls and ceiling, grey floor; one light panel
    0.6 wide, 1 mm below a hole in the ceiling, per 5 x 3.75 bay (12). One surface for the room
    and one per kind of furniture."""
    size_x, size_y, height = 20.0, 15.0, 3.0
    white, grey = (0.73, 0.73, 0.73), (0.4, 0.4, 0.4)
    low, high = (-size_x / 2, -size_y / 2, 0.0), (size_x / 2, size_y / 2, height)
    left, right, near, far, floor, _ceiling = box_faces(low, high, inward=True)
    quads = [(left, white), (right, white), (near, white), (far, white), (floor, grey)]
    bays_x, bays_y = 4, 4
    bay_x, bay_y = size_x / bays_x, size_y / bays_y
    for i in range(bays_x):
        for j in range(bays_y):
            x0, y0 = low[0] + i * bay_x, low[1] + j * bay_y
            bay_low, bay_high = (x0, y0), (x0 + bay_x, y0 + bay_y)
            if (i + j) % 4 == 3:  # a bay without a panel: plain ceiling (12 panels of 16 bays)
                quads.append((np.array([[x0, y0, height], [x0, y0 + bay_y, height], [x0 + bay_x, y0 + bay_y, height],
                                        [x0 + bay_x, y0, height]]), white))
                continue
            ring, light = ceiling_with_light(bay_low, bay_high, height, (x0 + bay_x / 2, y0 + bay_y / 2), 0.3)
            quads += [(quad, white) for quad in ring] + [(light, (0.78, 0.78, 0.78), (40.0, 34.0, 26.0))]
    surfaces = [_polygon_soup("room", [np.asarray(q[0]) for q in quads], [q[1] for q in quads],
                              [q[2] if len(q) > 2 else (0, 0, 0) for q in quads])]
    for name, ((a, b), colour) in WORKSTATION.items():
        faces = []
        for c in range(columns):
            for r in range(rows):
                corner = np.array([-9.8 + 1.95 * c, -7.3 + 3.0 * r, 0.0])
                faces += [f for k, f in enumerate(box_faces(corner + a, corner + b, inward=False)) if k != 4]
        surfaces.append(_polygon_soup(name, faces, [colour] * len(faces), [(0, 0, 0)] * len(faces)))
    return Scene(surfaces)


def ceiling_with_light(low, high, z: float, centre, half: float):
    """A ceiling at height z over [low, high] in x, y (facing down) with a square hole of half-size
    `half` at `centre`: the four quads around the hole, and the light panel 1 mm below it (facing down)."""
    (x0, y0), (x1, y1), (cx, cy) = low, high, centre
    a, b, c, d = cx - half, cx + half, cy - half, cy + half
    ring = [
        [[x0, y0, z], [x0, y1, z], [a, y1, z], [a, y0, z]],
        [[b, y0, z], [b, y1, z], [x1, y1, z], [x1, y0, z]],
        [[a, y0, z], [a, c, z], [b, c, z], [b, y0, z]],
        [[a, d, z], [a, y1, z], [b, y1, z], [b, d, z]],
    ]
    zl = z - 1e-3
    return ring, [[a, c, zl], [a, d, zl], [b, d, zl], [b, c, zl]]


def _wall_with_opening(x: float, span, height: float, door, door_height: float, facing: int) -> list:
    """A wall in the plane at x, over y in `span` and z in [0, height], facing +x (facing = 1) or -x
    (facing = -1), with a door over y in `door` and z in [0, door_height]: three quads around it."""
    (y0, y1), (d0, d1) = span, door
    quads = [
        [[x, y0, 0], [x, d0, 0], [x, d0, height], [x, y0, height]],
        [[x, d1, 0], [x, y1, 0], [x, y1, height], [x, d1, height]],
        [[x, d0, door_height], [x, d1, door_height], [x, d1, height], [x, d0, height]],
    ]
    quads = [np.array(q, dtype=np.float64) for q in quads]
    return quads if facing > 0 else [q[::-1].copy() for q in quads]


def _polygon_soup(name: str, quads: list[np.ndarray], reflectance: list, emission: list) -> Surface:
    positions = np.concatenate(quads)
    corners = np.arange(len(positions)).reshape(-1, 4)
    return Surface(name, positions, corners, np.array(reflectance, dtype=np.float64), np.array(emission, dtype=np.float64))
