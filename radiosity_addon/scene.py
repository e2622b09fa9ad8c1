"""Plain-data scene model: surfaces made of patches, with lightmap UVs and materials.

A *patch* is one face of the input mesh: a triangle or a quad (possibly non-planar).
Quads are rendered, traced and sampled as the two triangles (0,1,2) and (0,2,3), which is
what Blender's renderer and Embree see too, so an element always lies on the traced surface.
N-gons are split into triangle patches by the caller (`triangulate_polygons` fans them; the Blender
reader takes Blender's own render triangles, which follow concave outlines).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

NO_CORNER = -1  # fourth corner index of a triangle patch


@dataclass
class Surface:
    """One object to bake: its patches in world space and their materials.

    positions:     (V, 3) float64 world-space vertex positions.
    patch_corners: (P, 4) int, vertex indices of each patch; triangles have corner 3 == NO_CORNER.
    reflectance:   (P, 3) float64 diffuse reflectance per patch, RGB in [0, 1].
    emission:      (P, 3) float64 emitted exitance per patch (W/m^2 per channel, i.e. pi x radiance).
    lightmap_uv:   (P, 4, 2) float64 lightmap UV of each patch corner in [0, 1] (unused slots 0), or None
                   to have `atlas.parametrize` make them with xatlas.
    lightmap_size: (width, height) of the lightmap in texels, or None with lightmap_uv None.
    patch_source:  (P,) int, index of the input face each patch came from (n-gons give several patches).
    textures:      list of (h, w, 3) float arrays, scene-linear colour images (row 0 at the bottom,
                   Blender's order), sampled bilinearly with repeat through `material_uv`.
    material_uv:   (P, 4, 2) the material's own UVs per patch corner (for textures), or None.
    reflectance_texture, emission_texture: (P,) index into `textures` or -1; a textured patch's
                   reflectance (emission) is its flat value times the texture's colour at each element.
    corner_normals: (P, 4, 3) unit shading normals at each patch corner (smooth or custom split
                   normals, as Cycles shades), or None for the faces' own normals. Receivers weigh
                   incoming light by the interpolated shading normal; light is still exchanged
                   across the geometric surface.
    emission_sides: 1 if only the front (the side the winding faces) emits, 2 if both sides do, as
                   Cycles' mesh emission does.
    lightmap:      False for a surface that lights and shadows the others but gets no lightmap
                   (its entry in the bake's lightmaps is None).
    lightmap_scale: how many times the bake's lightmap density this surface gets (its texels are
                   `texel_size / lightmap_scale` across): more for a hero prop, less for a far wall.
    """

    name: str
    positions: np.ndarray
    patch_corners: np.ndarray
    reflectance: np.ndarray
    emission: np.ndarray
    lightmap_uv: np.ndarray | None = None
    lightmap_size: tuple[int, int] | None = None
    patch_source: np.ndarray | None = None
    textures: list[np.ndarray] = field(default_factory=list)
    material_uv: np.ndarray | None = None
    reflectance_texture: np.ndarray | None = None
    emission_texture: np.ndarray | None = None
    corner_normals: np.ndarray | None = None
    emission_sides: int = 1
    lightmap: bool = True
    lightmap_scale: float = 1.0

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.patch_corners = np.asarray(self.patch_corners, dtype=np.int64).reshape(-1, 4)
        count = len(self.patch_corners)
        self.reflectance = np.broadcast_to(np.asarray(self.reflectance, dtype=np.float64), (count, 3)).copy()
        self.emission = np.broadcast_to(np.asarray(self.emission, dtype=np.float64), (count, 3)).copy()
        if self.lightmap_uv is not None:
            self.lightmap_uv = np.asarray(self.lightmap_uv, dtype=np.float64).reshape(count, 4, 2)
        if self.material_uv is not None:
            self.material_uv = np.asarray(self.material_uv, dtype=np.float64).reshape(count, 4, 2)
        for name in ("reflectance_texture", "emission_texture"):
            value = getattr(self, name)
            setattr(self, name, np.full(count, -1, dtype=np.int64) if value is None else np.asarray(value, dtype=np.int64).reshape(count))
        if self.corner_normals is not None:
            self.corner_normals = np.asarray(self.corner_normals, dtype=np.float64).reshape(count, 4, 3)
        self.textures = [np.asarray(t, dtype=np.float64).reshape(t.shape[0], t.shape[1], -1)[..., :3] for t in self.textures]
        if self.patch_source is None:
            self.patch_source = np.arange(count)
        else:
            self.patch_source = np.asarray(self.patch_source, dtype=np.int64).reshape(count)

    @property
    def patch_count(self) -> int:
        return len(self.patch_corners)

    @property
    def is_quad(self) -> np.ndarray:
        return self.patch_corners[:, 3] != NO_CORNER

    def corner_positions(self) -> np.ndarray:
        """(P, 4, 3) each patch's corners, a triangle's first again in place of a fourth."""
        idx = np.where(self.is_quad[:, None] | (np.arange(4) < 3), self.patch_corners, self.patch_corners[:, :1])
        return self.positions[idx]

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """Split patches into triangles: (T, 3) vertex indices and (T,) patch index, plus the
        corner slots used (needed to look up per-corner UVs)."""
        corners = self.patch_corners
        quad = corners[:, 3] != NO_CORNER
        first = np.stack([corners[:, 0], corners[:, 1], corners[:, 2]], axis=1)
        second = np.stack([corners[quad, 0], corners[quad, 2], corners[quad, 3]], axis=1)
        tris = np.concatenate([first, second])
        patch_of_tri = np.concatenate([np.arange(len(corners)), np.flatnonzero(quad)])
        return tris, patch_of_tri

    def triangle_corner_slots(self) -> np.ndarray:
        """(T, 3) which of the patch's 4 corner slots each triangle corner is (matches `triangles`)."""
        quad_count = int(self.is_quad.sum())
        first = np.tile([0, 1, 2], (self.patch_count, 1))
        second = np.tile([0, 2, 3], (quad_count, 1))
        return np.concatenate([first, second])


def triangulate_polygons(polygons: list[list[int]] | list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Turn faces of any size into patches: triangles and quads are kept, n-gons are fan-split.

    Returns (P, 4) patch corners and (P,) index of the source polygon.
    """
    corners: list[list[int]] = []
    source: list[int] = []
    for index, polygon in enumerate(polygons):
        poly = [int(v) for v in polygon]
        if len(poly) == 3:
            corners.append(poly + [NO_CORNER])
            source.append(index)
        elif len(poly) == 4:
            corners.append(poly)
            source.append(index)
        elif len(poly) > 4:
            for k in range(1, len(poly) - 1):
                corners.append([poly[0], poly[k], poly[k + 1], NO_CORNER])
                source.append(index)
    return np.asarray(corners, dtype=np.int64).reshape(-1, 4), np.asarray(source, dtype=np.int64)


LAMP_KINDS = ("point", "spot", "sun", "area")
AREA_SHAPES = ("square", "rectangle", "disk", "ellipse")


@dataclass
class Lamp:
    """A light that is not a surface: it shoots before any element and receives nothing. Physical units:

    point, spot: `power` watts radiated (intensity power / 4 pi W/sr, a spot masks the same intensity
                 to its cone); `radius` > 0 spreads the source over a sphere for soft shadows.
                 soft_falloff (Blender's default): the source is instead a disc of that radius facing
                 each receiver, which dims it near the lamp, E = I cos / (d^2 + radius^2).
    sun:         `power` is irradiance (W/m^2) on a surface facing it; `radius` is its angular
                 radius in radians (soft shadows); `position` is unused.
    area:        one-sided Lambertian emitter of `power` watts over its shape (radiance
                 power / (pi area)), facing `direction`; `size` is its extent along `axis_u` and
                 along direction x axis_u.
    direction:   unit vector the lamp points along (spot axis, sun light travel, area normal).
    colour:      RGB multiplier of the power.
    spot_size:   full cone angle (radians); spot_blend in [0, 1] softens the edge like Blender's.
    """

    name: str
    kind: str
    colour: tuple[float, float, float] | np.ndarray = (1.0, 1.0, 1.0)
    power: float = 0.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    radius: float = 0.0
    spot_size: float = np.pi
    spot_blend: float = 0.0
    shape: str = "square"
    size: tuple[float, float] = (1.0, 1.0)
    axis_u: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    soft_falloff: bool = False

    def __post_init__(self) -> None:
        self.colour = np.asarray(self.colour, dtype=np.float64).reshape(3)
        self.position = np.asarray(self.position, dtype=np.float64).reshape(3)
        direction = np.asarray(self.direction, dtype=np.float64).reshape(3)
        length = np.linalg.norm(direction)
        self.direction = direction / length if length > 0 else direction
        axis = np.asarray(self.axis_u, dtype=np.float64).reshape(3)
        axis = axis - (axis @ self.direction) * self.direction  # keep it in the lamp's plane
        length = np.linalg.norm(axis)
        self.axis_u = axis / length if length > 0 else axis


@dataclass
class Scene:
    """Everything the engine bakes: surfaces (one lightmap each), lamps, and a uniform sky.

    sky: (3,) radiance of a uniform environment at infinity (Blender's world colour x strength);
    rays from an element that escape the scene receive it. Zero means no sky.
    viewpoint: (3,) where the scene is looked at from (Blender's scene camera), or None: a face lit
    on both sides bakes the side seen from there (preparation/orientation.py).
    """

    surfaces: list[Surface] = field(default_factory=list)
    lamps: list[Lamp] = field(default_factory=list)
    sky: np.ndarray = field(default_factory=lambda: np.zeros(3))
    viewpoint: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.sky = np.asarray(self.sky, dtype=np.float64).reshape(3)
        if self.viewpoint is not None:
            self.viewpoint = np.asarray(self.viewpoint, dtype=np.float64).reshape(3)

    def triangles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every surface's triangles, (T, 3, 3) corner positions; (T,) the patch each comes from,
        numbered across surfaces; and (S + 1,) each surface's first number (its patch p is
        first[s] + p)."""
        first = np.cumsum([0] + [s.patch_count for s in self.surfaces])
        parts = [s.triangles() for s in self.surfaces]
        corners = np.concatenate([s.positions[tris] for s, (tris, _) in zip(self.surfaces, parts)])
        patch = np.concatenate([first[k] + patch_of_tri for k, (_, patch_of_tri) in enumerate(parts)])
        return corners, patch, first
