"""Engine BakeResult -> Blender: one float atlas image, a lightmap UV layer per mesh, nodes per material.

Design (why an atlas): objects that share a material must each show their own lighting, but a material
can name only one image. So every baked object's lightmap is packed into one scene atlas image and each
mesh's `RadiosityLightmap` UV layer points into that object's own rectangle of it. The shared material
gets one set of nodes reading the atlas through that UV layer, and each object sees its own lighting:
no per-object material copies, the artist keeps editing their own materials, and Clear only has to
take out what was added. Nothing here runs before the engine has finished successfully, so a failed or
cancelled bake never touches the file.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import bpy
import numpy as np

from ..radiosity_addon.lightmap import polygon_loop_uvs
from . import names
from .scene_io import SceneRead, output_node

ATLAS_GAP = 2  # texels between objects' rectangles in the atlas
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
    image = bpy.data.images.get(names.IMAGE)
    if image is None or not image.get(names.TAG):
        image = bpy.data.images.new(names.IMAGE, width, height, float_buffer=True, alpha=True)
        image[names.TAG] = True
    colorspace = scene_linear_colorspace()
    if image.colorspace_settings.name != colorspace:  # changing it reloads the buffer: do it before writing
        image.colorspace_settings.name = colorspace
    if tuple(image.size) != (width, height):
        image.scale(width, height)
    return image


def _uv_layer(mesh: bpy.types.Mesh) -> bpy.types.MeshUVLoopLayer:
    """The lightmap UV layer, made once; the active and render-active UV layers stay as they were."""
    layer = mesh.uv_layers.get(names.UV_LAYER)
    if layer is not None:
        return layer
    active = mesh.uv_layers.active.name if mesh.uv_layers.active is not None else None
    render = next((uv.name for uv in mesh.uv_layers if uv.active_render), None)
    layer = mesh.uv_layers.new(name=names.UV_LAYER, do_init=False)
    if active is not None:
        mesh.uv_layers.active = mesh.uv_layers[active]
    if render is not None:
        mesh.uv_layers[render].active_render = True
    mesh[names.TAG] = True
    return layer


def _node(tree: bpy.types.NodeTree, name: str, kind: str, location: tuple[float, float]) -> bpy.types.Node:
    node = tree.nodes.get(name)
    if node is None or node.bl_idname != kind:
        if node is not None:
            tree.nodes.remove(node)
        node = tree.nodes.new(kind)
        node.name = name
        node.label = name
        node.location = location
    return node


def _wire_material(material: bpy.types.Material, image: bpy.types.Image,
                   reflectance: tuple[float, float, float]) -> None:
    """Add (or update) the bake nodes: UV Map -> Image 'Radiosity' -> Emission -> switch -> output."""
    tree = material.node_tree
    out = output_node(tree)
    if out is None:
        out = _node(tree, names.NODE_OUTPUT, "ShaderNodeOutputMaterial", (600, 0))
    x, y = out.location.x, out.location.y - 400
    uv = _node(tree, names.NODE_UV, "ShaderNodeUVMap", (x - 900, y))
    uv.uv_map = names.UV_LAYER
    tex = _node(tree, names.NODE_IMAGE, "ShaderNodeTexImage", (x - 700, y))
    tex.image = image
    tex.interpolation = "Linear"
    tex.extension = "EXTEND"
    emit = _node(tree, names.NODE_EMISSION, "ShaderNodeEmission", (x - 400, y))
    emit.inputs["Strength"].default_value = 1.0
    flat = _node(tree, names.NODE_DIFFUSE, "ShaderNodeEmission", (x - 400, y - 150))
    flat.inputs["Color"].default_value = (*reflectance, 1.0)
    flat.inputs["Strength"].default_value = 1.0
    view = _node(tree, names.NODE_VIEW, "ShaderNodeMixShader", (x - 200, y))
    switch = _node(tree, names.NODE_SWITCH, "ShaderNodeMixShader", (x - 50, y + 200))
    links = tree.links
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], emit.inputs["Color"])
    links.new(emit.outputs["Emission"], view.inputs[1])
    links.new(flat.outputs["Emission"], view.inputs[2])
    links.new(view.outputs["Shader"], switch.inputs[2])
    surface = out.inputs["Surface"]
    if surface.is_linked and surface.links[0].from_node != switch:
        links.new(surface.links[0].from_socket, switch.inputs[1])  # the original shading
    links.new(switch.outputs["Shader"], surface)
    material[names.TAG] = True


def apply_view(scene: bpy.types.Scene) -> None:
    """Set every baked material's switches from the scene's view setting."""
    props = getattr(scene, names.SCENE_PROPERTY)
    show_bake = 0.0 if props.view == "ORIGINAL" else 1.0
    flat = 1.0 if props.view == "DIFFUSE" else 0.0
    for material in bpy.data.materials:
        if material.node_tree is None or not material.get(names.TAG):
            continue
        switch = material.node_tree.nodes.get(names.NODE_SWITCH)
        view = material.node_tree.nodes.get(names.NODE_VIEW)
        if switch is not None:
            switch.inputs[0].default_value = show_bake
        if view is not None:
            view.inputs[0].default_value = flat


def exr_path(blend_path: str) -> str:
    """Where Save EXR puts the lightmap: a 'radiosity' folder beside the saved .blend."""
    return os.path.join(os.path.dirname(os.path.abspath(blend_path)), "radiosity", names.IMAGE.replace(" ", "_") + ".exr")


def save_lightmap_exr(image: bpy.types.Image, path: str, write_to: str | None = None) -> None:
    """Save the lightmap as OpenEXR; `path` becomes the image's file path. The bytes go to `write_to`
    instead when the caller moves that file to `path` itself (scripts/bake.py stages its outputs)."""
    image.filepath_raw = path
    image.file_format = "OPEN_EXR"
    image.save(filepath=write_to or path)


def write_result(scene: bpy.types.Scene, read: SceneRead, result, save_exr: bool = False) -> list[dict]:
    """Write a successful bake into the file; returns [{name, image, uv_layer}] per baked object."""
    lightmaps = result.lightmaps
    # Everything that can fail is checked and computed before the first write.
    for obj_read in read.objects:  # the scene may have changed while a modal bake ran
        obj = bpy.data.objects.get(obj_read.object_name)
        if obj is None or obj.data is None or obj.data.name != obj_read.mesh_name:
            raise ValueError(f"object '{obj_read.object_name}' changed during the bake; bake again")
        if len(obj.data.polygons) != len(obj_read.polygon_sizes):
            raise ValueError(f"object '{obj_read.object_name}' was edited during the bake; bake again")
        for material_name in obj_read.materials:
            if material_name is not None and material_name not in bpy.data.materials:
                raise ValueError(f"material '{material_name}' was removed during the bake; bake again")
    (width, height), places = pack_atlas([(lm.width, lm.height) for lm in lightmaps])
    atlas = np.zeros((height, width, 4), dtype=np.float32)
    loop_uvs = []
    for lm, place, obj_read, surface in zip(lightmaps, places, read.objects, read.scene.surfaces):
        atlas[place.y:place.y + lm.height, place.x:place.x + lm.width] = lm.pixels
        uv = polygon_loop_uvs(obj_read.polygon_sizes, lm.uv, surface.patch_source)
        uv = (uv * [lm.width, lm.height] + [place.x, place.y]) / [width, height]
        loop_uvs.append(uv.astype(np.float32))

    image = _atlas_image(width, height)
    image.pixels.foreach_set(atlas.ravel())
    image.update()
    if save_exr and bpy.data.filepath:
        path = exr_path(bpy.data.filepath)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        save_lightmap_exr(image, path)
    image.pack()

    objects = []
    wired: set[str] = set()
    for obj_read, uv in zip(read.objects, loop_uvs):
        obj = bpy.data.objects[obj_read.object_name]
        mesh = obj.data
        layer = _uv_layer(mesh)
        layer.data.foreach_set("uv", uv.ravel())
        mesh.update()
        obj[names.TAG] = True
        for material_name in obj_read.materials:
            if material_name is None or material_name in wired:
                continue
            wired.add(material_name)
            _wire_material(bpy.data.materials[material_name], image,
                           obj_read.reflectance_by_material[material_name])
        objects.append({"name": obj.name, "image": image.name, "uv_layer": names.UV_LAYER})
    apply_view(scene)
    return objects


def clear(scene: bpy.types.Scene) -> int:
    """Remove everything a bake added: nodes (rewiring the original shading back), UV layers, the atlas.
    Returns how many datablocks were touched."""
    touched = 0
    for material in bpy.data.materials:
        tree = material.node_tree
        if tree is None or not material.get(names.TAG):
            continue
        switch = tree.nodes.get(names.NODE_SWITCH)
        if switch is not None:
            original = switch.inputs[1].links[0].from_socket if switch.inputs[1].is_linked else None
            targets = [link.to_socket for link in switch.outputs["Shader"].links]
            for socket in targets:
                if original is not None:
                    tree.links.new(original, socket)
                else:
                    for link in list(socket.links):
                        tree.links.remove(link)
        for name in names.ADDED_NODES:
            node = tree.nodes.get(name)
            if node is not None:
                tree.nodes.remove(node)
        del material[names.TAG]
        touched += 1
    for mesh in bpy.data.meshes:
        layer = mesh.uv_layers.get(names.UV_LAYER)
        if layer is not None:
            mesh.uv_layers.remove(layer)
            touched += 1
        if names.TAG in mesh:
            del mesh[names.TAG]
    for obj in bpy.data.objects:
        if names.TAG in obj:
            del obj[names.TAG]
    image = bpy.data.images.get(names.IMAGE)
    if image is not None and image.get(names.TAG):
        bpy.data.images.remove(image)
        touched += 1
    return touched
