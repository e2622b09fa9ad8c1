"""Blender scene -> engine Scene: everything Cycles renders, as surfaces in world space, with lights.

The evaluated scene is the scene: `scene_items.flatten` walks the evaluated depsgraph into plain
items (every rendered copy of every surface, with its world matrix and origin), then each item
becomes an engine Surface (`scene_geometry`), its materials read by `scene_materials`, its lights
by `scene_lights`. Items that can carry a lightmap get one; the others still light and shadow
(Surface.lightmap False) and the report says why. Everything here runs in the main thread and
only reads: it never changes the file. The bake operator and scripts/bake.py both go through
`read_scene`.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..radiosity_addon.estimates import ObjectStats, SceneStats
from ..radiosity_addon.lightmaps.atlas import parametrize
from ..radiosity_addon.lightmaps.atlas_worker import AtlasWorker
from ..radiosity_addon.scene import Lamp, Scene, Surface
from ..radiosity_addon.settings import BakeInputError, BakeSettings
from . import names
from .scene_geometry import item_surface, merge_surfaces
from .scene_items import Account, Flattened, Item, flatten, lightmap_scale
from .scene_lights import lamp_from_light, lamp_skip_reason, read_world
from .scene_materials import GREY, MaterialRead, read_material, resolve_textures

log = logging.getLogger(__name__)


@dataclass
class LitSurface:
    """A surface that gets a lightmap: which scene surface it is and where its coordinates go back.

    object_name: the original object carrying the lightmap coordinates (for a collection copy, the
    instanced object); instancer: the collection instancer for a copy, None for the object itself.
    loops: (P, 4) the evaluated mesh's face corner of each patch corner; loop_count: its corners.
    """

    surface_index: int
    object_name: str
    instancer: str | None
    loops: np.ndarray
    loop_count: int
    materials: list[str | None]


@dataclass
class SceneRead:
    scene: Scene
    lit: list[LitSurface]
    materials: dict[str, tuple[MaterialRead, tuple[float, float, float]]]  # name -> (read, mean reflectance)
    accounts: list[Account] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    instancers: list[str] = field(default_factory=list)  # every object that instances others

    @property
    def skipped(self) -> list[str]:
        """One line per renderable object (or group of copies) that got no lightmap, with why."""
        return [account.line() for account in self.accounts if account.status != "baked"]


def scene_extent(view_layer: bpy.types.ViewLayer) -> tuple[float, float, SceneStats]:
    """Surface area and bounding-box diagonal, in world units, of what the view layer renders as
    surfaces (evaluated: modifiers and instances included; area exact for uniform scale), and what
    the pre-bake estimate needs of them (per object: its area, the sum of its faces' square-root
    areas, its faces and patches; the lamps that shine and whether the world does): cheap enough
    to run while drawing the panel."""
    # the context's evaluated depsgraph (a view layer's own may be unevaluated: bpy 4.2 crashes walking it)
    context = bpy.context
    depsgraph = context.evaluated_depsgraph_get() if context.view_layer == view_layer else view_layer.depsgraph
    area, low, high = 0.0, np.full(3, np.inf), np.full(3, -np.inf)
    meshes: dict[int, ObjectStats] = {}  # per mesh, unscaled
    objects, lamps = [], 0
    for instance in depsgraph.object_instances:
        evaluated = instance.object
        if evaluated.type == "LIGHT" and not evaluated.original.hide_render:
            lamps += lamp_skip_reason(evaluated.original) is None
        if evaluated.type != "MESH" or evaluated.original.hide_render or not len(evaluated.data.polygons):
            continue
        mesh = evaluated.data
        key = mesh.as_pointer()
        if key not in meshes:
            local = np.empty(len(mesh.polygons))
            mesh.polygons.foreach_get("area", local)
            sizes = np.empty(len(mesh.polygons), dtype=np.int64)
            mesh.polygons.foreach_get("loop_total", sizes)
            meshes[key] = ObjectStats.of(local, int(np.where(sizes <= 4, 1, sizes - 2).sum()))
        matrix = np.array(instance.matrix_world)
        scale = abs(float(np.linalg.det(matrix[:3, :3]))) ** (1.0 / 3.0)
        local = meshes[key]
        objects.append(ObjectStats(local.area * scale**2, local.root_area_sum * scale, local.faces, local.patches,
                                   lightmap_scale(evaluated.original)))
        area += objects[-1].area
        corners = np.array([list(c) for c in evaluated.bound_box]) @ matrix[:3, :3].T + matrix[:3, 3]
        low, high = np.minimum(low, corners.min(axis=0)), np.maximum(high, corners.max(axis=0))
    diagonal = float(np.linalg.norm(high - low)) if np.isfinite(low).all() else 0.0
    return area, diagonal, SceneStats(tuple(objects), lamps, _world_shines(view_layer.id_data))


def _world_shines(scene: bpy.types.Scene) -> bool:
    """Whether the world may light the scene (for the estimate; `read_world` reads it for the bake)."""
    world = scene.world
    if world is None:
        return False
    tree = world.node_tree
    background = next((n for n in tree.nodes if n.type == "BACKGROUND"), None) if tree is not None else None
    if background is None:
        return max(world.color) > 0
    colour = background.inputs["Color"]
    return background.inputs["Strength"].default_value > 0 and (colour.is_linked or max(colour.default_value[:3]) > 0)


def _slot_reads(item: Item, cache: dict, images: dict, notes: list[str]) -> list[MaterialRead]:
    reads = []
    for name in item.materials:
        if name is None:
            reads.append(GREY)
            continue
        if name not in cache:
            material = bpy.data.materials[name]
            cache[name] = resolve_textures(read_material(material, notes), material, images, notes)
        reads.append(cache[name][0])
    if item.materials and None in item.materials and item.lightmap_reason is None:
        notes.append(f"object '{item.name}': empty material slot, its faces are Cycles' default grey 0.8")
    return reads


def _loop_uv(uv: np.ndarray, loops: np.ndarray, loop_count: int, name: str) -> np.ndarray:
    """(L, 2) one lightmap coordinate per face corner from (P, 4, 2) per patch corner; the corners an
    n-gon's fan patches share must agree. Patches the layout left out (zero area: a fan triangle over
    collinear corners, as booleans make) are skipped; their corners are also another patch's."""
    out = np.zeros((loop_count, 2))
    edge1, edge2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    laid_out = np.abs(edge1[:, 0] * edge2[:, 1] - edge1[:, 1] * edge2[:, 0]) > 0
    valid = (loops >= 0) & laid_out[:, None]
    out[loops[valid]] = uv[valid]
    if np.abs(out[loops[valid]] - uv[valid]).max(initial=0.0) > 1e-6:
        raise BakeInputError(f"object '{name}': the lightmap atlas split an n-gon across charts; triangulate it")
    return out


def loop_lightmap_uv(uv: np.ndarray, lit: LitSurface) -> np.ndarray:
    return _loop_uv(uv, lit.loops, lit.loop_count, lit.object_name)


def read_scene(context: bpy.types.Context, settings: BakeSettings | None = None) -> SceneRead:
    """Read what the active view layer renders into an engine Scene, with its lamps and world light.

    `settings` (by default the scene's) gives the lightmap texel size for objects whose collection
    copies share one layout. Raises BakeInputError when nothing can be baked.
    """
    view_layer = context.view_layer
    if settings is None:
        settings = getattr(context.scene, names.SCENE_PROPERTY).to_settings(view_layer)
    flat = flatten(context)
    notes: list[str] = list(flat.notes)
    accounts = list(flat.accounts)
    material_cache: dict[str, tuple[MaterialRead, tuple[float, float, float]]] = {}
    images: dict[str, np.ndarray | None] = {}

    lit_items: list[tuple[Item, Surface, np.ndarray]] = []
    lighting: dict[tuple, list] = {}  # (object, instancer, reason) -> surfaces, merged per group
    for item in flat.items:
        surface, loops = item_surface(item, _slot_reads(item, material_cache, images, notes), images, notes)
        if item.lightmap_reason is None:
            lit_items.append((item, surface, loops))
        else:
            lighting.setdefault((item.object_name, item.instancer, item.copy, item.lightmap_reason), []).append(surface)
    if not lit_items:
        what = "; ".join(a.line() for a in accounts) or "no objects"
        if lighting:
            what = "; ".join(f"'{key[0]}': {key[3]}" for key in lighting)
            raise BakeInputError(f"nothing in view layer '{view_layer.name}' can carry a lightmap ({what})")
        raise BakeInputError(f"no visible surface to bake in view layer '{view_layer.name}' ({what})")

    surfaces, lit = _lit_surfaces(lit_items, _shared_layouts(lit_items, settings), accounts)
    for (object_name, instancer, _, reason), parts in lighting.items():
        name = object_name if instancer is None else f"{instancer} / {object_name}"
        if len(parts) > 1:
            name += f" ({len(parts)} copies)"
        surfaces.append(merge_surfaces(name, parts))
        accounts.append(Account(name, "lighting only", reason))

    lamps = _lamps(flat, notes)
    sky = read_world(context.scene, notes)
    instancers = sorted({item.instancer for item in flat.items if item.instancer is not None})
    for line in (a.line() for a in accounts if a.status != "baked"):
        log.info("%s", line)
    camera = context.scene.camera
    viewpoint = np.array(camera.matrix_world.translation) if camera is not None else None
    return SceneRead(scene=Scene(surfaces=surfaces, lamps=lamps, sky=sky, viewpoint=viewpoint), lit=lit, materials=material_cache,
                     accounts=accounts, notes=notes, instancers=instancers)


def _shared_layouts(lit_items: list[tuple[Item, Surface, np.ndarray]],
                    settings: BakeSettings) -> dict[str, tuple[np.ndarray, tuple[int, int]]]:
    """Object -> (per corner lightmap coordinates, lightmap size) of each object whose collection
    copies share one layout."""
    # Collection copies of one object share its lightmap layout (one set of coordinates per mesh):
    # lay it out once, on the object's own surface if it is lit, else on its first copy.
    layouts: dict[str, tuple[np.ndarray, tuple[int, int]]] = {}
    shared = {item.object_name for item, _, _ in lit_items if item.copy == "collection"}
    with AtlasWorker() as atlases:
        for item, surface, loops in sorted(lit_items, key=lambda t: t[0].copy != "own"):
            if item.object_name in shared and item.object_name not in layouts:
                uv, size = parametrize(surface, settings.texel_for(surface.lightmap_scale), settings.padding, atlases)
                layouts[item.object_name] = (_loop_uv(uv, loops, item.mesh.loop_count, item.name), size)
    return layouts


def _lit_surfaces(lit_items: list[tuple[Item, Surface, np.ndarray]], layouts: dict[str, tuple[np.ndarray, tuple[int, int]]],
                  accounts: list[Account]) -> tuple[list[Surface], list[LitSurface]]:
    """The surfaces that get a lightmap (a shared layout's coordinates set on each copy) and where
    their coordinates go back; each is accounted for as baked."""
    surfaces: list[Surface] = []
    lit: list[LitSurface] = []
    for item, surface, loops in lit_items:
        if item.object_name in layouts:
            loop_uv, size = layouts[item.object_name]
            surface.lightmap_uv = np.where((loops >= 0)[..., None], loop_uv[np.maximum(loops, 0)], 0.0)
            surface.lightmap_size = size
        lit.append(LitSurface(len(surfaces), item.object_name, item.instancer, loops, item.mesh.loop_count,
                              item.materials))
        surfaces.append(surface)
        accounts.append(Account(item.name, "baked",
                                "its own rectangle of the lightmap" if item.copy == "own"
                                else f"a collection copy with its own rectangle (read through '{item.instancer}')"))
    return surfaces, lit


def _lamps(flat: Flattened, notes: list[str]) -> list[Lamp]:
    """The engine lamps of the lights flattened, noting each one not baked and why."""
    lamps = []
    for light in flat.lights:
        reason = lamp_skip_reason(light.light.original)
        if reason is not None:
            notes.append(f"lamp '{light.name}': {reason}, not baked")
            continue
        lamp = lamp_from_light(light.light, light.name, notes, light.matrix)
        if lamp is not None:
            lamps.append(lamp)
    for name, reason in flat.skipped_lights:
        notes.append(f"lamp '{name}': {reason}, not baked")
    return lamps
