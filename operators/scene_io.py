"""Blender scene -> engine Scene: visible evaluated meshes in world space, with their materials.

Everything here runs in the main thread (it touches bpy) and only reads: it never changes the file.
The bake operator and scripts/bake.py both go through `read_scene`.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..radiosity_addon.scene import Scene, Surface, triangulate_polygons
from ..radiosity_addon.settings import BakeInputError
from . import names

log = logging.getLogger(__name__)

DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)
MAX_UV_LAYERS = 8  # Blender's limit per mesh


@dataclass
class MaterialRead:
    """What the engine needs from one material: diffuse reflectance and emitted exitance (W/m^2)."""

    reflectance: tuple[float, float, float]
    emission: tuple[float, float, float]


@dataclass
class ObjectRead:
    """One baked object: its name, the original mesh, and the face layout the UVs are written back for."""

    object_name: str
    mesh_name: str
    polygon_sizes: np.ndarray  # (F,) loops per face, Blender's order
    materials: list[str | None]  # material name per slot as read (None: empty slot)
    reflectance_by_material: dict[str, tuple[float, float, float]]


@dataclass
class SceneRead:
    scene: Scene
    objects: list[ObjectRead]
    skipped: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


# --- materials -------------------------------------------------------------------------------


def _socket_colour(socket: bpy.types.NodeSocket) -> tuple[float, float, float]:
    value = socket.default_value
    return (float(value[0]), float(value[1]), float(value[2]))


def _shader_terms(socket: bpy.types.NodeSocket | None, material: bpy.types.Material, notes: list[str],
                  depth: int = 0) -> tuple[np.ndarray, np.ndarray] | None:
    """(reflectance, emitted radiance) of the shader plugged into `socket`, or None if not understood."""
    if socket is None or not socket.is_linked or depth > 16:
        return np.zeros(3), np.zeros(3)
    link = socket.links[0]
    node = link.from_node
    if node.type == "REROUTE":
        return _shader_terms(node.inputs[0], material, notes, depth + 1)
    if node.name == names.NODE_SWITCH:  # our own switch from an earlier bake: read the original shading
        return _shader_terms(node.inputs[1], material, notes, depth + 1)
    if node.type == "BSDF_PRINCIPLED":
        base = node.inputs["Base Color"]
        if base.is_linked:
            reflectance = np.array(material.diffuse_color[:3], dtype=np.float64)
            notes.append(f"material '{material.name}': Base Color is linked to a node graph; "
                         f"used its Viewport Display colour {tuple(round(c, 3) for c in reflectance)}")
        else:
            reflectance = np.array(_socket_colour(base))
        colour = node.inputs["Emission Color"]
        strength = node.inputs["Emission Strength"]
        if colour.is_linked or strength.is_linked:
            notes.append(f"material '{material.name}': Emission is linked to a node graph; emission ignored")
            emission = np.zeros(3)
        else:
            emission = np.array(_socket_colour(colour)) * float(strength.default_value)
        return reflectance, emission
    if node.type == "BSDF_DIFFUSE":
        colour = node.inputs["Color"]
        if colour.is_linked:
            notes.append(f"material '{material.name}': Diffuse Color is linked to a node graph; "
                         "used its Viewport Display colour")
            return np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3)
        return np.array(_socket_colour(colour)), np.zeros(3)
    if node.type == "EMISSION":
        colour, strength = node.inputs["Color"], node.inputs["Strength"]
        if colour.is_linked or strength.is_linked:
            notes.append(f"material '{material.name}': Emission shader inputs are linked; emission ignored")
            return np.zeros(3), np.zeros(3)
        return np.zeros(3), np.array(_socket_colour(colour)) * float(strength.default_value)
    if node.type == "ADD_SHADER":
        first = _shader_terms(node.inputs[0], material, notes, depth + 1)
        second = _shader_terms(node.inputs[1], material, notes, depth + 1)
        if first is None or second is None:
            return None
        return first[0] + second[0], first[1] + second[1]
    if node.type == "MIX_SHADER" and not node.inputs[0].is_linked:
        fac = float(node.inputs[0].default_value)
        first = _shader_terms(node.inputs[1], material, notes, depth + 1)
        second = _shader_terms(node.inputs[2], material, notes, depth + 1)
        if first is None or second is None:
            return None
        return (1 - fac) * first[0] + fac * second[0], (1 - fac) * first[1] + fac * second[1]
    return None


def output_node(tree: bpy.types.NodeTree) -> bpy.types.Node | None:
    """The Material Output that Cycles renders (falls back to any output)."""
    node = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    if node is None:
        node = next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"), None)
    return node


def read_material(material: bpy.types.Material, notes: list[str]) -> MaterialRead:
    """Reflectance and exitance (pi x Blender's emitted radiance) of a material's default input values."""
    terms = None
    tree = material.node_tree
    if tree is not None:
        out = output_node(tree)
        if out is not None:
            terms = _shader_terms(out.inputs["Surface"], material, notes)
    if terms is None:
        notes.append(f"material '{material.name}': shader not understood (only Principled BSDF, Diffuse BSDF, "
                     "Emission, Add and Mix Shader are read); used its Viewport Display colour")
        terms = (np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3))
    reflectance = np.clip(np.nan_to_num(terms[0]), 0.0, 1.0)
    emission = np.maximum(np.nan_to_num(terms[1]), 0.0) * math.pi
    return MaterialRead(tuple(float(c) for c in reflectance), tuple(float(c) for c in emission))


# --- objects ---------------------------------------------------------------------------------


def visible_mesh_objects(view_layer: bpy.types.ViewLayer) -> tuple[list[bpy.types.Object], list[str]]:
    """Visible mesh objects of the view layer, and the names of the hidden ones."""
    visible, hidden = [], []
    for obj in view_layer.objects:
        if obj.type != "MESH":
            continue
        (visible if obj.visible_get(view_layer=view_layer) else hidden).append(obj)
    return visible, [o.name for o in hidden]


def _mesh_arrays(mesh: bpy.types.Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    vertex_count, polygon_count, loop_count = len(mesh.vertices), len(mesh.polygons), len(mesh.loops)
    co = np.empty(vertex_count * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    sizes = np.empty(polygon_count, dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    material_index = np.empty(polygon_count, dtype=np.int32)
    mesh.polygons.foreach_get("material_index", material_index)
    loop_vertex = np.empty(loop_count, dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loop_vertex)
    return co.reshape(-1, 3).astype(np.float64), sizes, material_index, loop_vertex


def read_scene(context: bpy.types.Context) -> SceneRead:
    """Read every visible mesh object of the active view layer into an engine Scene.

    Raises BakeInputError when nothing can be baked (no visible meshes). Objects without faces or
    materials, and objects whose modifiers change topology or whose mesh another baked object already
    uses, are skipped with a line in `skipped`.
    """
    view_layer = context.view_layer
    depsgraph = context.evaluated_depsgraph_get()
    objects, hidden = visible_mesh_objects(view_layer)
    if not objects:
        if hidden:
            raise BakeInputError(f"no visible mesh objects in view layer '{view_layer.name}' "
                                 f"(hidden: {', '.join(sorted(hidden))})")
        raise BakeInputError(f"no mesh objects in view layer '{view_layer.name}'")

    skipped: list[str] = []
    notes: list[str] = []
    surfaces: list[Surface] = []
    reads: list[ObjectRead] = []
    material_cache: dict[str, MaterialRead] = {}
    meshes_used: dict[str, str] = {}
    for obj in sorted(objects, key=lambda o: o.name):
        mesh = obj.data
        if len(mesh.polygons) == 0:
            skipped.append(f"object '{obj.name}': no faces")
            continue
        slot_materials = [slot.material for slot in obj.material_slots]
        if not any(m is not None for m in slot_materials):
            skipped.append(f"object '{obj.name}': no material")
            continue
        if mesh.name in meshes_used:
            skipped.append(f"object '{obj.name}': shares mesh '{mesh.name}' with '{meshes_used[mesh.name]}' "
                           "(one lightmap UV layer per mesh; make it single-user to bake it)")
            continue
        if mesh.uv_layers.get(names.UV_LAYER) is None and len(mesh.uv_layers) >= MAX_UV_LAYERS:
            raise BakeInputError(f"object '{obj.name}': mesh '{mesh.name}' already has {MAX_UV_LAYERS} UV layers, "
                                 "no room for the lightmap layer")
        evaluated = obj.evaluated_get(depsgraph)
        eval_mesh = evaluated.to_mesh()
        try:
            if len(eval_mesh.polygons) != len(mesh.polygons) or len(eval_mesh.loops) != len(mesh.loops):
                skipped.append(f"object '{obj.name}': its modifiers change the topology "
                               "(apply them to bake it)")
                continue
            co, sizes, material_index, loop_vertex = _mesh_arrays(eval_mesh)
            matrix = np.array(evaluated.matrix_world, dtype=np.float64)
        finally:
            evaluated.to_mesh_clear()
        meshes_used[mesh.name] = obj.name
        positions = co @ matrix[:3, :3].T + matrix[:3, 3]

        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        polygons = [loop_vertex[s:s + n] for s, n in zip(starts, sizes)]
        corners, source = triangulate_polygons(polygons)

        slot_reads: list[MaterialRead] = []
        for material in slot_materials:
            if material is None:
                slot_reads.append(MaterialRead(DEFAULT_REFLECTANCE, (0.0, 0.0, 0.0)))
                continue
            if material.name not in material_cache:
                material_cache[material.name] = read_material(material, notes)
            slot_reads.append(material_cache[material.name])
        if any(m is None for m in slot_materials):
            notes.append(f"object '{obj.name}': empty material slot, its faces use grey {DEFAULT_REFLECTANCE[0]}")
        slot_of_face = np.clip(material_index, 0, len(slot_reads) - 1)
        reflectance_table = np.array([m.reflectance for m in slot_reads], dtype=np.float64)
        emission_table = np.array([m.emission for m in slot_reads], dtype=np.float64)
        slot_of_patch = slot_of_face[source]
        surfaces.append(Surface(
            name=obj.name,
            positions=positions,
            patch_corners=corners,
            reflectance=reflectance_table[slot_of_patch],
            emission=emission_table[slot_of_patch],
            patch_source=source,
        ))
        reads.append(ObjectRead(
            object_name=obj.name,
            mesh_name=mesh.name,
            polygon_sizes=sizes.astype(np.int64),
            materials=[m.name if m is not None else None for m in slot_materials],
            reflectance_by_material={m.name: material_cache[m.name].reflectance
                                     for m in slot_materials if m is not None},
        ))
    if not surfaces:
        raise BakeInputError("nothing to bake: " + "; ".join(skipped))
    for line in skipped:
        log.info("skipped %s", line)
    return SceneRead(scene=Scene(surfaces=surfaces), objects=reads, skipped=skipped, notes=notes)
