"""The evaluated scene flattened into plain items: what Cycles renders, one entry per rendered copy.

Like glTF-Blender-IO's importer builds a virtual node tree before it makes anything, the bake first
walks `depsgraph.object_instances` once and keeps plain data: for every rendered copy of a surface,
its world matrix, which original object (and instancer) it comes from, its evaluated mesh as arrays,
and whether it can carry a lightmap; for lights, the evaluated light and its matrix. Everything that
could be rendered but takes no part is accounted for with a reason. Nothing here writes.

What the evaluated depsgraph shows (checked in bpy 4.2 and 5.0): a mesh object is one item with its
whole modifier stack applied; a curve, text, surface or metaball object shows as its container plus
its evaluated mesh as an instance of itself; collection instances, geometry-nodes instances and
particle instances are items with `is_instance` and their instancer as `parent`. Objects hidden in the
viewport are absent; objects disabled for renders are present and left out here, as Cycles does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..radiosity_addon.settings import BakeInputError
from . import names

# Object types that render as surfaces, and the ones that take a Geometry Nodes modifier (and so can
# carry lightmap coordinates: checked, `modifiers.new` returns None on surfaces; metaballs take none)
SURFACE_TYPES = ("MESH", "CURVE", "FONT", "SURFACE", "META")
CARRIES_LIGHTMAP = ("MESH", "CURVE", "FONT")
OTHER_RENDERED = {"CURVES": "hair curves", "POINTCLOUD": "a point cloud", "VOLUME": "a volume",
                  "GPENCIL": "grease pencil", "GREASEPENCIL": "grease pencil"}
TYPE_WORDS = {"SURFACE": "a NURBS surface", "META": "a metaball"}


@dataclass
class MeshData:
    """An evaluated mesh as arrays, in the object's local space (shared by every copy of it)."""

    positions: np.ndarray  # (V, 3) float64
    polygon_sizes: np.ndarray  # (F,) loops per face
    loop_vertex: np.ndarray  # (L,) vertex of each face corner
    material_index: np.ndarray  # (F,)
    corner_normals: np.ndarray  # (L, 3) shading normals, as Cycles shades
    uv: dict[str, np.ndarray]  # UV map name -> (L, 2)
    render_uv: str | None  # the active render UV map
    ngon_triangles: np.ndarray  # (T, 3) corners of the n-gons' render triangles (Blender's, as Cycles')
    ngon_of_triangle: np.ndarray  # (T,) the face of each

    @property
    def loop_count(self) -> int:
        return len(self.loop_vertex)


@dataclass
class Item:
    """One rendered copy of a surface.

    copy: "own" (the object's own geometry), "collection" (a collection instance's copy),
    "particles" or "instances" (geometry-nodes, vertex or face instances).
    lightmap_reason: why it gets no lightmap (it still lights and shadows), None if it can carry one.
    """

    name: str
    object_name: str
    instancer: str | None
    copy: str
    matrix: np.ndarray
    mesh: MeshData
    materials: list[str | None]
    lightmap_reason: str | None = None
    lightmap_scale: float = 1.0  # the object's Lightmap Scale (its own, for a copy of it too)


@dataclass
class LightItem:
    name: str
    light: bpy.types.Object  # evaluated; valid while the depsgraph is
    matrix: np.ndarray


@dataclass
class Account:
    """What became of one renderable object (or group of copies): baked, lighting only or excluded."""

    name: str
    status: str  # "baked", "lighting only", "excluded"
    reason: str

    def line(self) -> str:
        return f"'{self.name}': {self.status}, {self.reason}"


@dataclass
class Flattened:
    items: list[Item] = field(default_factory=list)
    lights: list[LightItem] = field(default_factory=list)
    accounts: list[Account] = field(default_factory=list)
    skipped_lights: list[tuple[str, str]] = field(default_factory=list)  # (name, why)
    notes: list[str] = field(default_factory=list)


def mesh_data(mesh: bpy.types.Mesh) -> MeshData:
    vertex_count, polygon_count, loop_count = len(mesh.vertices), len(mesh.polygons), len(mesh.loops)
    co = np.empty(vertex_count * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    sizes = np.empty(polygon_count, dtype=np.int64)
    mesh.polygons.foreach_get("loop_total", sizes)
    material_index = np.empty(polygon_count, dtype=np.int64)
    mesh.polygons.foreach_get("material_index", material_index)
    loop_vertex = np.empty(loop_count, dtype=np.int64)
    mesh.loops.foreach_get("vertex_index", loop_vertex)
    normals = np.empty(loop_count * 3, dtype=np.float32)
    mesh.corner_normals.foreach_get("vector", normals)  # 4.1+: smooth, sharp edges and custom normals
    uv = {}
    for layer in mesh.uv_layers:
        values = np.empty(loop_count * 2, dtype=np.float32)
        layer.data.foreach_get("uv", values)
        uv[layer.name] = values.reshape(-1, 2).astype(np.float64)
    render = next((layer.name for layer in mesh.uv_layers if layer.active_render), None)
    if render is None and len(mesh.uv_layers):
        render = mesh.uv_layers[0].name
    triangles, faces = np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    if polygon_count and sizes.max() > 4:
        count = len(mesh.loop_triangles)
        triangles = np.empty(count * 3, dtype=np.int64)
        faces = np.empty(count, dtype=np.int64)
        mesh.loop_triangles.foreach_get("loops", triangles)
        mesh.loop_triangles.foreach_get("polygon_index", faces)
        keep = sizes[faces] > 4
        triangles, faces = triangles.reshape(-1, 3)[keep], faces[keep]
    return MeshData(co.reshape(-1, 3).astype(np.float64), sizes, loop_vertex, material_index,
                    normals.reshape(-1, 3).astype(np.float64), uv, render, triangles, faces)


def _indirect_only_objects(view_layer: bpy.types.ViewLayer) -> set[str]:
    """Objects in collections set Indirect Only for this view layer (Cycles: light, but not seen)."""
    found: set[str] = set()

    def walk(layer_collection, inherited: bool) -> None:
        flag = inherited or bool(getattr(layer_collection, "indirect_only", False))
        if flag:
            found.update(o.name for o in layer_collection.collection.objects)
        for child in layer_collection.children:
            walk(child, flag)

    walk(view_layer.layer_collection, False)
    return found


def _is_holdout(obj: bpy.types.Object) -> bool:
    # Object.is_holdout (3.0+); reading obj.cycles instead would add Cycles' settings to the object in 4.2
    return bool(getattr(obj, "is_holdout", False))


NO_ID = 2147483647  # an unused level of `persistent_id`


def _copy_kind(instance, obj: bpy.types.Object, parent: bpy.types.Object | None) -> str:
    if not instance.is_instance or parent is None:
        return "own"
    if parent == obj:
        # a curve, text, surface or metaball's mesh is an instance of itself at the first level only;
        # any other self-instance is geometry a Geometry Nodes modifier instanced
        return "own" if obj.type != "MESH" and tuple(instance.persistent_id)[1] == NO_ID else "instances"
    if instance.particle_system is not None:
        return "particles"
    if parent.instance_type == "COLLECTION" and parent.instance_collection is not None and \
            obj.name in parent.instance_collection.all_objects:
        return "collection"
    return "instances"


def _lightmap_reason(obj: bpy.types.Object, parent: bpy.types.Object | None, copy: str,
                     materials: list[str | None], indirect: set[str]) -> str | None:
    if copy == "particles":
        return (f"a particle copy of '{obj.name}' from '{parent.name}': particle copies share their source's "
                "mesh and coordinates, so none can hold a lightmap of its own")
    if copy == "instances":
        source = f"of '{obj.name}' " if obj != parent else ""
        return (f"a geometry-nodes (or vertex/face) instance {source}made by '{parent.name}': instances share "
                "their source's mesh and coordinates, so none can hold a lightmap of its own")
    if _is_holdout(obj) or (parent is not None and _is_holdout(parent)):
        # checked: a Cycles Diffuse bake of a floor under a holdout emitter is the same as without holdout
        return "a holdout: Cycles renders a hole there but lights the others with it"
    if obj.name in indirect or (parent is not None and parent.name in indirect):
        return "in an Indirect Only collection: Cycles does not show it, only its light"
    if obj.type not in CARRIES_LIGHTMAP:
        return f"{TYPE_WORDS.get(obj.type, obj.type.lower())} takes no modifiers, so nothing can carry its lightmap"
    if obj.library is not None:
        return "linked from a library (read-only here)"
    if not any(m is not None for m in materials):
        return "no material to show a lightmap in (it lights and shadows as Cycles' default grey 0.8)"
    return None


def render_differences(obj: bpy.types.Object) -> list[str]:
    """The modifiers that evaluate differently for renders than in the viewport (the bake reads the
    viewport's evaluation; where the render's corner count differs, renders show the original shading)."""
    found = []
    for modifier in obj.modifiers:
        if modifier.type == "NODES" and modifier.node_group is not None and \
                modifier.node_group.get(names.TAG) == names.ROLE_WRITER:
            continue
        if modifier.show_viewport != modifier.show_render:
            found.append(f"'{modifier.name}' is {'on' if modifier.show_render else 'off'} for renders only")
        elif modifier.show_viewport and modifier.type in ("SUBSURF", "MULTIRES"):
            viewport = modifier.levels
            render = modifier.render_levels
            if viewport != render:
                found.append(f"'{modifier.name}' has {render} render levels, {viewport} in the viewport")
    data = obj.data
    if obj.type in ("CURVE", "FONT") and data.render_resolution_u not in (0, data.resolution_u):
        found.append(f"its render resolution is {data.render_resolution_u}, {data.resolution_u} in the viewport")
    return found


def lightmap_scale(obj: bpy.types.Object) -> float:
    """An object's Lightmap Scale (1 where the extension's property is not there: a bare bpy)."""
    return float(getattr(obj, names.OBJECT_LIGHTMAP_SCALE, 1.0))


def checked_lightmap_scale(obj: bpy.types.Object) -> float:
    """An object's Lightmap Scale, refused (BakeInputError) unless it is a number above 0."""
    scale = lightmap_scale(obj)
    if not (math.isfinite(scale) and scale > 0):
        raise BakeInputError(f"object '{obj.name}': its Lightmap Scale must be above 0, got {scale:g}")
    return scale


def flatten(context: bpy.types.Context) -> Flattened:
    """Walk the evaluated depsgraph once into plain items (see the module's docstring)."""
    view_layer = context.view_layer
    depsgraph = context.evaluated_depsgraph_get()
    walk = _Walk(_indirect_only_objects(view_layer))
    for instance in depsgraph.object_instances:
        _take(walk, instance)
    _account_unseen(walk, view_layer)
    out = walk.out
    out.accounts = [Account(name, "excluded", reason) for name, reason in sorted(walk.excluded.items())]
    return out


@dataclass
class _Walk:
    """What the walk over the depsgraph's instances gathers: `out` the items, lights and notes so
    far; `indirect` the objects in Indirect Only collections."""

    indirect: set[str]
    out: Flattened = field(default_factory=Flattened)
    meshes: dict[int, MeshData] = field(default_factory=dict)  # evaluated mesh -> its read, shared by its copies
    seen: set[str] = field(default_factory=set)  # original objects that appear (own geometry or as a container)
    copies: dict[tuple, int] = field(default_factory=dict)  # (instancer, object, kind) -> count, to name and account for copies
    excluded: dict[str, str] = field(default_factory=dict)


@dataclass
class _Instance:
    """One of the depsgraph's object instances: the evaluated object, its original `obj`, `owner`
    the original instancer of a copy (None for the object's own geometry) and the copy's `kind`
    (see Item.copy)."""

    instance: bpy.types.DepsgraphObjectInstance
    evaluated: bpy.types.Object
    obj: bpy.types.Object
    owner: bpy.types.Object | None
    kind: str

    @property
    def full_name(self) -> str:
        return self.obj.name if self.owner is None else f"{self.owner.name} / {self.obj.name}"


def _take(walk: _Walk, instance: bpy.types.DepsgraphObjectInstance) -> None:
    """Take one instance: a light, an item, an object left out with its reason, or nothing (a
    container whose mesh follows)."""
    evaluated = instance.object
    obj = evaluated.original
    parent = instance.parent.original if instance.parent is not None else None
    kind = _copy_kind(instance, obj, parent)
    if kind == "own":
        walk.seen.add(obj.name)
    one = _Instance(instance, evaluated, obj, parent if kind != "own" else None, kind)
    owner = one.owner
    disabled = obj.hide_render or (owner is not None and owner.hide_render)
    if evaluated.type == "LIGHT":
        if disabled:
            walk.out.skipped_lights.append((one.full_name, "disabled in renders"))
        else:
            walk.out.lights.append(LightItem(one.full_name, evaluated, np.array(instance.matrix_world, dtype=np.float64)))
        return
    if disabled:
        walk.excluded[one.full_name] = "disabled in renders"
        return
    if evaluated.type in OTHER_RENDERED:
        walk.excluded[obj.name] = f"{OTHER_RENDERED[evaluated.type]} is not a surface the bake can light"
        return
    if evaluated.type != "MESH":  # a curve, text, surface or metaball's container: its mesh follows
        return
    if not obj.visible_diffuse or (owner is not None and not owner.visible_diffuse):
        walk.excluded[obj.name] = "its Ray Visibility excludes Diffuse: it takes no part in diffuse light"
        return
    data = _mesh_read(walk.meshes, one)
    if len(data.polygon_sizes) == 0:
        if kind == "own":
            walk.excluded[obj.name] = "no faces"
        return
    walk.out.items.append(_item(walk, one, data))


def _mesh_read(meshes: dict[int, MeshData], one: _Instance) -> MeshData:
    """The instance's evaluated mesh as arrays, read once for all the copies that share it."""
    mesh = one.evaluated.data
    # An object's evaluated mesh lives as long as the depsgraph, so copies of it share one read;
    # geometry instanced by Geometry Nodes (and a curve's own mesh) is temporary: read each time
    shared = one.kind in ("collection", "particles") or not one.instance.is_instance
    key = mesh.as_pointer()
    if not shared:
        return mesh_data(mesh)
    if key not in meshes:
        meshes[key] = mesh_data(mesh)
    return meshes[key]


def _item(walk: _Walk, one: _Instance, data: MeshData) -> Item:
    """The item of an instance with faces: named after its instancer and number among its copies,
    with why it gets no lightmap, if it gets none."""
    obj, owner, kind = one.obj, one.owner, one.kind
    if kind == "own" and obj.type in CARRIES_LIGHTMAP:
        differences = render_differences(obj)
        if differences:
            walk.out.notes.append(f"object '{obj.name}': baked as the viewport shows it; {'; '.join(differences)}: "
                                  "renders show its lightmap only where they have the same faces")
    materials = [slot.material.original.name if slot.material is not None else None
                 for slot in one.evaluated.material_slots]
    count_key = (owner.name if owner else None, obj.name, kind)
    walk.copies[count_key] = walk.copies.get(count_key, 0) + 1
    number = walk.copies[count_key]
    if owner is None:
        name = obj.name
    else:
        name = f"{owner.name} / {obj.name}" + (f" #{number}" if kind != "collection" or number > 1 else "")
    reason = _lightmap_reason(obj, owner, kind, materials, walk.indirect)
    if kind == "collection" and number > 1 and reason is None:
        reason = (f"a second copy of '{obj.name}' under '{owner.name}' (nested instancing): it shows the first "
                  "copy's light, one lightmap rectangle per instancer and object")
    return Item(name, obj.name, owner.name if owner else None, kind, np.array(one.instance.matrix_world, dtype=np.float64),
                data, materials, reason, checked_lightmap_scale(obj))


def _account_unseen(walk: _Walk, view_layer: bpy.types.ViewLayer) -> None:
    """Account for the view layer's renderable objects that the depsgraph did not show."""
    for obj in view_layer.objects:
        if obj is None or obj.name in walk.seen or obj.name in walk.excluded:
            continue
        if obj.type in SURFACE_TYPES or obj.type in OTHER_RENDERED:
            if obj.hide_render:
                walk.excluded[obj.name] = "disabled in renders"
            elif not obj.visible_get(view_layer=view_layer):
                walk.excluded[obj.name] = "hidden in the viewport"
            else:
                walk.excluded[obj.name] = "renders nothing (no faces)"
        elif obj.type == "LIGHT" and not obj.visible_get(view_layer=view_layer):
            walk.out.skipped_lights.append((obj.name, "hidden in the view layer"))
