"""Engine BakeResult -> Blender: one float atlas image, lightmap coordinates per baked object, one
node per material.

Why an atlas: objects that share a material must each show their own lighting, but a material can
name only one image. So every baked surface's lightmap is packed into one scene atlas image. Each
baked object's coordinates point into its own rectangle; they reach its rendered (evaluated) mesh
through the writer modifier (wiring.py) without applying or touching the user's modifiers, so a
mirrored half, an array copy or a subdivided face each has texels of its own. The collection copies
of an object share its coordinates: they are laid out as blocks, one block per instancer holding
all the objects it instances at the same places, and the instancer's COPY property shifts them into
its block. Nothing here runs before the engine has finished successfully, so a failed or cancelled
bake never touches the file; everything is checked before the first write.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import bpy
import numpy as np

from . import names, wiring
from .scene_io import LitSurface, SceneRead, loop_lightmap_uv
from .scene_items import CARRIES_LIGHTMAP

ATLAS_GAP = 2  # texels between rectangles in the atlas
MAX_ATLAS_SIZE = 16384


@dataclass
class Placement:
    x: int
    y: int
    width: int
    height: int


def pack_atlas(sizes: list[tuple[int, int]]) -> tuple[tuple[int, int], list[Placement]]:
    """Shelf-pack (width, height) rectangles; returns the atlas size and each rectangle's place."""
    area = sum((w + ATLAS_GAP) * (h + ATLAS_GAP) for w, h in sizes)
    atlas_width = max(max(w for w, _ in sizes), int(math.ceil(math.sqrt(area))))
    order = sorted(range(len(sizes)), key=lambda i: -sizes[i][1])
    places: list[Placement | None] = [None] * len(sizes)
    x = y = shelf = 0
    for i in order:
        w, h = sizes[i]
        if x > 0 and x + w > atlas_width:
            x, y, shelf = 0, y + shelf + ATLAS_GAP, 0
        places[i] = Placement(x, y, w, h)
        x += w + ATLAS_GAP
        shelf = max(shelf, h)
    atlas_height = y + shelf
    if max(atlas_width, atlas_height) > MAX_ATLAS_SIZE:
        raise ValueError(f"lightmap atlas would be {atlas_width} x {atlas_height} texels; increase 'spacing'")
    return (atlas_width, atlas_height), places  # type: ignore[return-value]


@dataclass
class Layout:
    """Where everything goes: the atlas size, each lit surface's texel origin, each baked object's
    template origin (where its coordinates point) and each collection instancer's offset."""

    size: tuple[int, int]
    surface_origin: dict[int, tuple[int, int]]
    template_origin: dict[str, tuple[int, int]]
    instancer_offset: dict[str, tuple[int, int]]


def layout(lit: list[LitSurface], sizes: dict[int, tuple[int, int]]) -> Layout:
    """Objects instanced together (transitively) form a group, packed once as a block; every
    collection instancer of a group gets its own copy of the block (the first one takes the
    template block when none of the group's objects is rendered itself)."""
    template = {}  # object -> its template surface (its own, else its first copy)
    for surface in sorted(lit, key=lambda s: (s.instancer is not None, s.surface_index)):
        template.setdefault(surface.object_name, surface)
    parent = {name: name for name in template}

    def root(name: str) -> str:
        while parent[name] != name:
            parent[name] = parent[parent[name]]
            name = parent[name]
        return name

    members_of: dict[str, set[str]] = {}
    for surface in lit:
        if surface.instancer is not None:
            members_of.setdefault(surface.instancer, set()).add(surface.object_name)
    for members in members_of.values():
        first, *rest = sorted(members)
        for other in rest:
            parent[root(other)] = root(first)
    groups: dict[str, list[str]] = {}
    for name in sorted(template):
        groups.setdefault(root(name), []).append(name)
    blocks: list[tuple[int, int]] = []
    member_offset: dict[str, tuple[int, int]] = {}
    template_block: dict[str, int] = {}
    instancer_block: dict[str, int] = {}
    own = {s.object_name for s in lit if s.instancer is None}
    for key, members in groups.items():
        block_size, places = pack_atlas([sizes[template[m].surface_index] for m in members])
        for member, place in zip(members, places):
            member_offset[member] = (place.x, place.y)
        template_block[key] = len(blocks)
        blocks.append(block_size)
        users = sorted(e for e, m in members_of.items() if root(next(iter(m))) == key)
        for number, instancer in enumerate(users):
            if number == 0 and not own.intersection(members):
                instancer_block[instancer] = template_block[key]
            else:
                instancer_block[instancer] = len(blocks)
                blocks.append(block_size)
    size, places = pack_atlas(blocks)
    origin = [(p.x, p.y) for p in places]

    def at(block: int, member: str) -> tuple[int, int]:
        return origin[block][0] + member_offset[member][0], origin[block][1] + member_offset[member][1]

    template_origin = {m: at(template_block[root(m)], m) for m in template}
    surface_origin = {s.surface_index: at(template_block[root(s.object_name)] if s.instancer is None
                                          else instancer_block[s.instancer], s.object_name) for s in lit}
    instancer_offset = {}
    for instancer, block in instancer_block.items():
        key = root(next(iter(members_of[instancer])))
        base = origin[template_block[key]]
        instancer_offset[instancer] = (origin[block][0] - base[0], origin[block][1] - base[1])
    return Layout(size, surface_origin, template_origin, instancer_offset)


def scene_linear_colorspace() -> str:
    """The identifier of the scene-linear colour space, looked up in this Blender's colour management."""
    items = [item.identifier for item in
             bpy.types.ColorManagedInputColorspaceSettings.bl_rna.properties["name"].enum_items]
    for wanted in ("scene_linear", "Linear Rec.709", "Linear"):
        if wanted in items:
            return wanted
    return next((i for i in items if i.lower().startswith("linear")), items[0])


def _atlas_image(width: int, height: int) -> bpy.types.Image:
    """The bake's atlas image, made once and resized in place on a re-bake."""
    found = wiring.tagged(bpy.data.images, names.ROLE_ATLAS)
    image = found[0] if found else None
    if image is None:
        image = bpy.data.images.new(names.IMAGE, width, height, float_buffer=True, alpha=True)
        image[names.TAG] = names.ROLE_ATLAS
    colorspace = scene_linear_colorspace()
    if image.colorspace_settings.name != colorspace:  # changing it reloads the buffer: do it before writing
        image.colorspace_settings.name = colorspace
    if tuple(image.size) != (width, height):
        image.scale(width, height)
    return image


def apply_view(scene: bpy.types.Scene) -> None:
    """Set the shader group's view switches from the scene's view setting (one group serves every
    baked material)."""
    props = getattr(scene, names.SCENE_PROPERTY)
    wiring.set_group_value(names.VALUE_SHOW_BAKE, 0.0 if props.view == "ORIGINAL" else 1.0)
    wiring.set_group_value(names.VALUE_SHOW_DIFFUSE, 1.0 if props.view == "DIFFUSE" else 0.0)


# --- objects ------------------------------------------------------------------------------------------


def _remove_wiring(obj: bpy.types.Object) -> None:
    """Take the bake's modifier, its carrier and the bake's properties off an object."""
    for modifier in [m for m in obj.modifiers if wiring.is_our_modifier(m)]:
        carrier = modifier.get(wiring.writer_inputs(modifier.node_group)["Carrier"])
        obj.modifiers.remove(modifier)
        if carrier is not None and carrier.get(names.TAG) == names.ROLE_CARRIER:
            _remove_carrier(carrier)
    for key in (names.OBJECT_ID, names.COPY, names.TAG):
        if key in obj:
            del obj[key]


def _carrier(name: str, coordinates: np.ndarray) -> bpy.types.Object:
    """A hidden object whose mesh's vertices are an object's lightmap coordinates, one per corner."""
    mesh = bpy.data.meshes.new(names.CARRIER_PREFIX + name)
    mesh.vertices.add(len(coordinates))
    co = np.zeros((len(coordinates), 3), dtype=np.float32)
    co[:, :2] = coordinates
    mesh.vertices.foreach_set("co", co.ravel())
    mesh[names.TAG] = names.ROLE_CARRIER
    carrier = bpy.data.objects.new(names.CARRIER_PREFIX + name, mesh)
    carrier[names.TAG] = names.ROLE_CARRIER
    carrier.use_fake_user = True  # referenced only by the modifier: keep it through save and reload
    return carrier


def _remove_carrier(carrier: bpy.types.Object) -> None:
    mesh = carrier.data
    bpy.data.objects.remove(carrier)
    if mesh is not None and mesh.users == 0 and mesh.get(names.TAG) == names.ROLE_CARRIER:
        bpy.data.meshes.remove(mesh)


def _remove_unused_carriers(keep: set[str]) -> None:
    for carrier in wiring.tagged(bpy.data.objects, names.ROLE_CARRIER):
        if carrier.name not in keep:
            _remove_carrier(carrier)


def _wired_objects() -> list[bpy.types.Object]:
    """User objects carrying the bake's modifier or properties (a list: unwiring removes carriers)."""
    return [o for o in bpy.data.objects if o.get(names.TAG) == names.ROLE_OBJECT
            or any(wiring.is_our_modifier(m) for m in o.modifiers)]


def _instancers_in_file() -> list[bpy.types.Object]:
    """Every object that can instance others (so its COPY must not let a copy show its source's light)."""
    return [o for o in bpy.data.objects if o.library is None and (
        o.instance_type != "NONE" or len(o.particle_systems)
        or any(m.type == "NODES" and not wiring.is_our_modifier(m) for m in o.modifiers))]


def _check(read: SceneRead) -> None:
    """The scene may have changed while a modal bake ran: refuse before writing anything."""
    for lit in read.lit:
        obj = bpy.data.objects.get(lit.object_name)
        if obj is None or obj.type not in CARRIES_LIGHTMAP or obj.library is not None:
            raise ValueError(f"object '{lit.object_name}' changed during the bake; bake again")
        if lit.instancer is not None and bpy.data.objects.get(lit.instancer) is None:
            raise ValueError(f"object '{lit.instancer}' was removed during the bake; bake again")
        for material_name in lit.materials:
            if material_name is not None and material_name not in bpy.data.materials:
                raise ValueError(f"material '{material_name}' was removed during the bake; bake again")


def exr_path(blend_path: str) -> str:
    """Where Save EXR puts the lightmap: a 'radiosity' folder beside the saved .blend."""
    return os.path.join(os.path.dirname(os.path.abspath(blend_path)), "radiosity", names.IMAGE.replace(" ", "_") + ".exr")


def save_lightmap_exr(image: bpy.types.Image, path: str, write_to: str | None = None) -> None:
    """Save the lightmap as OpenEXR; `path` becomes the image's file path. The bytes go to `write_to`
    instead when the caller moves that file to `path` itself (scripts/bake.py stages its outputs)."""
    image.filepath_raw = path
    image.file_format = "OPEN_EXR"
    image.save(filepath=write_to or path)


def write_result(scene: bpy.types.Scene, read: SceneRead, result, save_exr: bool = False,
                 store: str = "irradiance") -> list[dict]:
    """Write a successful bake into the file; returns [{name, instancer, image}] per baked surface."""
    _check(read)
    lightmaps = result.lightmaps
    baked = [lit for lit in read.lit if lightmaps[lit.surface_index] is not None]  # the engine skips zero-area ones
    if not baked:
        raise ValueError("no object got a lightmap")
    sizes = {lit.surface_index: (lightmaps[lit.surface_index].width, lightmaps[lit.surface_index].height)
             for lit in baked}
    places = layout(baked, sizes)
    atlas = _atlas_pixels(baked, lightmaps, places)
    templates = _templates(baked, lightmaps, places)
    image = _atlas_image(*places.size)
    image.pixels.foreach_set(atlas.ravel())
    image.update()
    if save_exr and bpy.data.filepath:
        path = exr_path(bpy.data.filepath)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        save_lightmap_exr(image, path)
    image.pack()

    writer = wiring.writer_group()
    group = wiring.shader_group(image, writer[names.ATTRIBUTE_KEY])
    group.nodes[names.VALUE_STORE].outputs[0].default_value = 1.0 if store == "irradiance" else 0.0
    _wire_objects(templates, places, writer)
    _wire_materials(read, baked, group)
    for obj in templates:
        bpy.data.objects[obj].update_tag()
    apply_view(scene)
    surfaces = read.scene.surfaces
    return [{"name": surfaces[lit.surface_index].name, "object": lit.object_name, "instancer": lit.instancer,
             "image": image.name} for lit in baked]


def _atlas_pixels(baked: list[LitSurface], lightmaps: list, places: Layout) -> np.ndarray:
    """(height, width, 4) the atlas: every baked surface's lightmap at its place."""
    width, height = places.size
    atlas = np.zeros((height, width, 4), dtype=np.float32)
    for lit in baked:
        lm = lightmaps[lit.surface_index]
        x, y = places.surface_origin[lit.surface_index]
        atlas[y:y + lm.height, x:x + lm.width] = lm.pixels
    return atlas


def _templates(baked: list[LitSurface], lightmaps: list, places: Layout) -> dict[str, np.ndarray]:
    """Each baked object's (L, 2) atlas coordinates of its corners, from its template surface (its
    own, else its first copy's)."""
    width, height = places.size
    templates: dict[str, np.ndarray] = {}  # object -> (L, 2) atlas coordinates of its corners
    for lit in sorted(baked, key=lambda s: (s.instancer is not None, s.surface_index)):
        if lit.object_name in templates:
            continue
        lm = lightmaps[lit.surface_index]
        x, y = places.template_origin[lit.object_name]
        loop_uv = loop_lightmap_uv(lm.uv, lit)  # raises before any write if an n-gon was split
        templates[lit.object_name] = (loop_uv * [lm.width, lm.height] + [x, y]) / [width, height]
    return templates


def _wire_objects(templates: dict[str, np.ndarray], places: Layout, writer: bpy.types.NodeTree) -> None:
    """Give each baked object the writer modifier and its carrier, each collection instancer its
    copy's offset and every other instancer none; objects baked before and not now lose their wiring."""
    width, height = places.size
    inputs = wiring.writer_inputs(writer)
    touched: set[str] = set()
    carriers: set[str] = set()
    for number, object_name in enumerate(sorted(templates), start=1):
        obj = bpy.data.objects[object_name]
        _remove_wiring(obj)
        carrier = _carrier(object_name, templates[object_name])
        carriers.add(carrier.name)
        modifier = obj.modifiers.new(names.MODIFIER, "NODES")
        modifier.node_group = writer
        modifier[inputs["Carrier"]] = carrier
        modifier[inputs["Id"]] = float(number)
        modifier[inputs["Corners"]] = int(len(templates[object_name]))
        modifier.show_in_editmode = False
        obj[names.OBJECT_ID] = float(number)
        obj[names.COPY] = (0.0, 0.0, float(number))
        obj[names.TAG] = names.ROLE_OBJECT
        touched.add(object_name)
    for instancer, (dx, dy) in places.instancer_offset.items():
        obj = bpy.data.objects[instancer]
        obj[names.COPY] = (dx / width, dy / height, names.COPY_ALL_INSTANCED)
        obj[names.TAG] = names.ROLE_OBJECT
        touched.add(instancer)
    for obj in _instancers_in_file():
        if obj.name not in touched:
            obj[names.COPY] = (0.0, 0.0, names.COPY_NONE)
            obj[names.TAG] = names.ROLE_OBJECT
            touched.add(obj.name)
    for obj in _wired_objects():  # objects baked before and not now: their wiring goes
        if obj.name not in touched:
            _remove_wiring(obj)
    _remove_unused_carriers(carriers)


def _wire_materials(read: SceneRead, baked: list[LitSurface], group: bpy.types.NodeTree) -> None:
    """Wire the baked surfaces' materials to the shader group; unwire materials baked before and not now."""
    used = {name for lit in baked for name in lit.materials if name is not None}
    for name in sorted(used):
        material_read, mean = read.materials[name]
        if wiring.wire_material(bpy.data.materials[name], group, material_read, mean):
            read.notes.append(f"material '{name}': shading inside a node group keeps no specular response after the "
                              "bake (only its baked diffuse light shows)")
    for material in bpy.data.materials:
        if material.name not in used and names.TAG in material:
            wiring.unwire_material(material)


def clear(scene: bpy.types.Scene) -> int:
    """Remove everything a bake added: the material nodes (the original shading goes back), the
    modifiers, carriers and object properties, the node groups and the atlas. Returns how many
    datablocks were touched."""
    touched = 0
    for material in bpy.data.materials:
        if names.TAG in material or (material.node_tree is not None and wiring.our_nodes(material.node_tree)):
            wiring.unwire_material(material)
            touched += 1
    for obj in _wired_objects():
        _remove_wiring(obj)
        touched += 1
    _remove_unused_carriers(set())
    for role in (names.ROLE_SHADER, names.ROLE_WRITER):
        for tree in wiring.tagged(bpy.data.node_groups, role):
            bpy.data.node_groups.remove(tree)
            touched += 1
    for image in wiring.tagged(bpy.data.images, names.ROLE_ATLAS):
        bpy.data.images.remove(image)
        touched += 1
    return touched
