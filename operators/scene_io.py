"""Blender scene -> engine Scene: visible evaluated meshes in world space, with their materials.

Everything here runs in the main thread (it touches bpy) and only reads: it never changes the file.
The bake operator and scripts/bake.py both go through `read_scene`.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import bpy
import numpy as np

from ..radiosity_addon.estimates import ObjectStats, SceneStats
from ..radiosity_addon.scene import Lamp, Scene, Surface, triangulate_polygons
from ..radiosity_addon.settings import BakeInputError
from . import names

log = logging.getLogger(__name__)

DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)
MAX_UV_LAYERS = 8  # Blender's limit per mesh


@dataclass
class TextureUse:
    """An Image Texture node driving a colour input: the image and the UV map it reads ("" = the mesh's
    active render UV map)."""

    image: str
    uv_map: str


@dataclass
class MaterialRead:
    """What the engine needs from one material: diffuse reflectance and emitted exitance (W/m^2),
    each flat or a flat factor times an image texture (reflectance 1 and the texture, for instance)."""

    reflectance: tuple[float, float, float]
    emission: tuple[float, float, float]
    reflectance_texture: TextureUse | None = None
    emission_texture: TextureUse | None = None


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


# --- images ----------------------------------------------------------------------------------

MAX_TEXTURE_SIDE = 1024  # larger images are box-filtered down (the VPL spacing is far coarser)
LINEAR_SPACES = ("Linear Rec.709", "scene_linear", "Non-Color", "Linear CIE-XYZ E", "Linear CIE-XYZ D65")


def srgb_to_linear(values: np.ndarray) -> np.ndarray:
    """The sRGB transfer function's inverse (IEC 61966-2-1)."""
    return np.where(values <= 0.04045, values / 12.92, ((values + 0.055) / 1.055) ** 2.4)


def image_linear_rgb(image: bpy.types.Image, notes: list[str]) -> np.ndarray | None:
    """(h, w, 3) float64 scene-linear colour of an image, row 0 at the bottom, or None if it has no pixels.

    Checked in bpy 5.0.1: `image.pixels` of a byte (8-bit) image returns the stored values / 255, still
    sRGB-encoded for an sRGB image (0.5 written to an sRGB PNG reads back 0.502), so those are decoded
    here; float images hold scene-linear values already (Blender converts float buffers on load).
    """
    width, height = (int(c) for c in image.size)
    if width <= 0 or height <= 0 or not image.has_data and len(image.pixels) == 0:
        notes.append(f"image '{image.name}': no pixels (missing file?)")
        return None
    channels = int(image.channels)
    pixels = np.empty(width * height * channels, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    pixels = pixels.reshape(height, width, channels)
    if channels >= 3:
        rgb = pixels[..., :3].astype(np.float64)
    else:  # grey (+ alpha)
        rgb = np.repeat(pixels[..., :1].astype(np.float64), 3, axis=2)
    space = image.colorspace_settings.name
    if not image.is_float:
        if space == "sRGB":
            rgb = srgb_to_linear(rgb)
        elif space not in LINEAR_SPACES:
            notes.append(f"image '{image.name}': colour space '{space}' not converted (read as linear)")
    factor = int(math.ceil(max(width, height) / MAX_TEXTURE_SIDE))
    if factor > 1:
        h, w = height // factor * factor, width // factor * factor
        rgb = rgb[:h, :w].reshape(h // factor, factor, w // factor, factor, 3).mean(axis=(1, 3))
        notes.append(f"image '{image.name}': {width}x{height} averaged down to {w // factor}x{h // factor} "
                     "for the bake")
    return np.ascontiguousarray(np.clip(np.nan_to_num(rgb), 0.0, None))


# --- materials -------------------------------------------------------------------------------


def _socket_colour(socket: bpy.types.NodeSocket) -> tuple[float, float, float]:
    value = socket.default_value
    return (float(value[0]), float(value[1]), float(value[2]))


def _linked_node(socket: bpy.types.NodeSocket) -> tuple[bpy.types.Node, bpy.types.NodeSocket] | None:
    """The node (and its output) feeding `socket`, through reroutes; None if unlinked."""
    for _ in range(32):
        if not socket.is_linked:
            return None
        link = socket.links[0]
        if not link.is_valid or link.is_muted:
            return None
        if link.from_node.type != "REROUTE":
            return link.from_node, link.from_socket
        socket = link.from_node.inputs[0]
    return None


def _texture_use(socket: bpy.types.NodeSocket, material: bpy.types.Material,
                 notes: list[str]) -> TextureUse | None:
    """The image texture plugged straight into a colour socket (its Color output), or None if the
    socket is fed by anything else."""
    found = _linked_node(socket)
    if found is None:
        return None
    node, output = found
    if node.type != "TEX_IMAGE" or output.identifier != "Color" or node.image is None:
        return None
    if node.projection != "FLAT":
        return None
    if node.extension != "REPEAT":
        notes.append(f"material '{material.name}': image '{node.image.name}' extension {node.extension} "
                     "read as REPEAT")
    uv_map = ""
    vector = _linked_node(node.inputs["Vector"])
    if vector is not None and vector[0].type == "MAPPING":
        notes.append(f"material '{material.name}': Mapping node before image '{node.image.name}' ignored")
        vector = _linked_node(vector[0].inputs["Vector"])
    if vector is not None:
        source, source_output = vector
        if source.type == "UVMAP":
            uv_map = source.uv_map
        elif source.type == "TEX_COORD" and source_output.identifier == "UV":
            uv_map = ""
        else:
            return None  # generated, object, ... coordinates: not a UV lookup
    return TextureUse(node.image.name, uv_map)


# A shader's terms: flat reflectance, flat emitted radiance, and the textures multiplying them.
Terms = tuple[np.ndarray, np.ndarray, "TextureUse | None", "TextureUse | None"]


def _colour_input(socket: bpy.types.NodeSocket, material: bpy.types.Material, notes: list[str],
                  what: str) -> tuple[np.ndarray, TextureUse | None] | None:
    """A colour socket's value: (flat, None) unlinked, ((1,1,1), texture) from an image, None otherwise."""
    if not socket.is_linked:
        return np.array(_socket_colour(socket)), None
    texture = _texture_use(socket, material, notes)
    if texture is not None:
        return np.ones(3), texture
    return None


def _combine(first: Terms, second: Terms, weights: tuple[float, float]) -> Terms | None:
    """Weighted sum of two shaders' terms; a texture survives only when the other side contributes
    nothing of that kind (one flat-times-texture term per kind is all a patch holds)."""
    out = []
    for flat_index, tex_index in ((0, 2), (1, 3)):
        a_flat, b_flat = weights[0] * first[flat_index], weights[1] * second[flat_index]
        a_tex, b_tex = first[tex_index], second[tex_index]
        if a_tex is not None and b_tex is not None:
            return None
        if (a_tex is not None and b_flat.any()) or (b_tex is not None and a_flat.any()):
            return None
        out.append((a_flat + b_flat, a_tex or b_tex))
    return out[0][0], out[1][0], out[0][1], out[1][1]


def _shader_terms(socket: bpy.types.NodeSocket | None, material: bpy.types.Material, notes: list[str],
                  depth: int = 0) -> Terms | None:
    """(reflectance, emitted radiance, reflectance texture, emission texture) of the shader plugged
    into `socket`, or None if not understood."""
    none = (np.zeros(3), np.zeros(3), None, None)
    if socket is None or not socket.is_linked or depth > 16:
        return none
    link = socket.links[0]
    node = link.from_node
    if node.type == "REROUTE":
        return _shader_terms(node.inputs[0], material, notes, depth + 1)
    if node.name == names.NODE_SWITCH:  # our own switch from an earlier bake: read the original shading
        return _shader_terms(node.inputs[1], material, notes, depth + 1)
    if node.type == "BSDF_PRINCIPLED":
        base = _colour_input(node.inputs["Base Color"], material, notes, "Base Color")
        if base is None:
            base = (np.array(material.diffuse_color[:3], dtype=np.float64), None)
            notes.append(f"material '{material.name}': Base Color is linked to a node graph; "
                         f"used its Viewport Display colour {tuple(round(c, 3) for c in base[0])}")
        colour = node.inputs["Emission Color"]
        strength = node.inputs["Emission Strength"]
        emission = None if strength.is_linked else _colour_input(colour, material, notes, "Emission Color")
        if emission is None:
            notes.append(f"material '{material.name}': Emission is linked to a node graph; emission ignored")
            emission = (np.zeros(3), None)
        else:
            emission = (emission[0] * float(strength.default_value), emission[1])
            if not emission[0].any():
                emission = (emission[0], None)
        return base[0], emission[0], base[1], emission[1]
    if node.type == "BSDF_DIFFUSE":
        colour = _colour_input(node.inputs["Color"], material, notes, "Color")
        if colour is None:
            notes.append(f"material '{material.name}': Diffuse Color is linked to a node graph; "
                         "used its Viewport Display colour")
            return np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3), None, None
        return colour[0], np.zeros(3), colour[1], None
    if node.type == "EMISSION":
        strength = node.inputs["Strength"]
        colour = None if strength.is_linked else _colour_input(node.inputs["Color"], material, notes, "Color")
        if colour is None:
            notes.append(f"material '{material.name}': Emission shader inputs are linked; emission ignored")
            return none
        flat = colour[0] * float(strength.default_value)
        return np.zeros(3), flat, None, colour[1] if flat.any() else None
    if node.type == "ADD_SHADER":
        first = _shader_terms(node.inputs[0], material, notes, depth + 1)
        second = _shader_terms(node.inputs[1], material, notes, depth + 1)
        if first is None or second is None:
            return None
        return _combine(first, second, (1.0, 1.0))
    if node.type == "MIX_SHADER" and not node.inputs[0].is_linked:
        fac = float(node.inputs[0].default_value)
        first = _shader_terms(node.inputs[1], material, notes, depth + 1)
        second = _shader_terms(node.inputs[2], material, notes, depth + 1)
        if first is None or second is None:
            return None
        if fac <= 0.0:
            return first
        if fac >= 1.0:
            return second
        return _combine(first, second, (1.0 - fac, fac))
    return None


def output_node(tree: bpy.types.NodeTree) -> bpy.types.Node | None:
    """The Material Output that Cycles renders (falls back to any output)."""
    node = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    if node is None:
        node = next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"), None)
    return node


def read_material(material: bpy.types.Material, notes: list[str]) -> MaterialRead:
    """Reflectance and exitance (pi x Blender's emitted radiance) of a material, each flat or times
    an image texture when the colour input is wired straight from an Image Texture node."""
    terms = None
    tree = material.node_tree
    if tree is not None:
        out = output_node(tree)
        if out is not None:
            terms = _shader_terms(out.inputs["Surface"], material, notes)
    if terms is None:
        notes.append(f"material '{material.name}': shader not understood (only Principled BSDF, Diffuse BSDF, "
                     "Emission, Add and Mix Shader, with plain or image-texture colours, are read); "
                     "used its Viewport Display colour")
        terms = (np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3), None, None)
    reflectance = np.clip(np.nan_to_num(terms[0]), 0.0, 1.0)
    emission = np.maximum(np.nan_to_num(terms[1]), 0.0) * math.pi
    return MaterialRead(tuple(float(c) for c in reflectance), tuple(float(c) for c in emission),
                        terms[2] if reflectance.any() else None, terms[3] if emission.any() else None)


# --- lamps and world --------------------------------------------------------------------------
#
# Blender's light units, measured against the physical model of radiosity_addon.scene.Lamp with Cycles
# bakes of a white plane (bench/lamp_calibration.py, 256 samples, 64 x 64 texels; the ratio is Cycles'
# irradiance over the model's for the Blender numbers taken literally, mean over the lit texels):
#   point  energy P watts -> intensity P / (4 pi) W/sr:   ratio 1.0000 (radius 0), 0.9986 (radius 0.1 m at 2 m)
#          radius r: Soft Falloff off is a sphere (exactly the point's irradiance above the horizon),
#          on (the default) a disc facing the receiver, I cos / (d^2 + r^2): Cycles' point.h; measured
#          on a floor 1 m below a 0.3 m lamp, ours / Cycles per brightness octile 0.9998-1.0021 for
#          the sphere (tests/blender/test_lamps_textures_world.py checks both)
#   spot   the same intensity inside the cone:            ratio 1.0001 (blend 0, inside), 1.0002 (blend 0.5);
#          Cycles' mask is smoothstep((cos - cos(size/2)) / ((1 - cos(size/2)) blend)), the engine's
#   sun    strength S -> irradiance S W/m^2 facing it:    ratio 1.0000
#   area   energy P watts over the shape, one-sided:      ratio 1.0000 (square, rectangle), 1.0001 (disk, ellipse)
#          "Normalize" off: energy is per m^2 (ratio 1.0000 with power = energy x area); object scale
#          multiplies the size (ratio 1.0000)
#   every lamp: exposure multiplies by 2^exposure (ratio 0.9986 = the radius case), colour per channel;
#   the light's Diffuse factor is EEVEE-only: Cycles ignores it (measured ratio 2.000 for factor 0.5).
# So no conversion factor is needed in Blender 5.0: Blender's lamp units are the physical ones.


def _lamp_skip_reason(obj: bpy.types.Object, view_layer: bpy.types.ViewLayer) -> str | None:
    if not obj.visible_get(view_layer=view_layer):
        return "hidden in the view layer"
    if obj.hide_render:
        return "disabled in renders"
    if not obj.visible_diffuse:
        return "its Ray Visibility excludes Diffuse"
    light = obj.data
    if light.type == "AREA" and getattr(light.cycles, "is_portal", False):
        return "a light portal (emits nothing)"
    if light.energy <= 0 or max(light.color) <= 0:
        return "zero power"
    return None


def lamp_from_light(obj: bpy.types.Object, name: str, notes: list[str]) -> Lamp | None:
    """The engine Lamp of an evaluated Blender light object, in physical units (see above)."""
    light = obj.data
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    position = matrix[:3, 3]
    scale = np.linalg.norm(matrix[:3, :3], axis=0)
    direction = -matrix[:3, 2]  # lights point along their local -Z
    axis_u = matrix[:3, 0]
    power = float(light.energy) * 2.0 ** float(getattr(light, "exposure", 0.0))  # Blender 4.2 has none
    colour = np.array(light.color[:3], dtype=np.float64)
    if getattr(light, "use_temperature", False):
        notes.append(f"lamp '{name}': colour temperature not read; used its Color only")
    if getattr(light, "use_nodes", False):
        notes.append(f"lamp '{name}': light node tree ignored; used its Color and Power")
    if abs(float(getattr(light, "diffuse_factor", 1.0)) - 1.0) > 1e-6:
        notes.append(f"lamp '{name}': Diffuse factor ignored (EEVEE only; Cycles ignores it too)")
    if not light.use_shadow or not obj.visible_shadow:
        notes.append(f"lamp '{name}': casts no shadow in Blender; baked with shadows")
    kind = light.type
    if kind in ("POINT", "SPOT"):
        lamp = Lamp(name=name, kind=kind.lower(), colour=colour, power=power, position=position,
                    direction=direction, radius=float(light.shadow_soft_size), axis_u=axis_u,
                    soft_falloff=bool(getattr(light, "use_soft_falloff", False)))
        if kind == "SPOT":
            lamp.spot_size = float(light.spot_size)
            lamp.spot_blend = float(light.spot_blend)
            if getattr(light, "use_square", False):
                notes.append(f"lamp '{name}': square spot baked as a round cone")
            if np.ptp(scale) > 1e-6 * scale.max():
                notes.append(f"lamp '{name}': non-uniform object scale (an elliptic cone in Cycles) ignored")
        return lamp
    if kind == "SUN":
        return Lamp(name=name, kind="sun", colour=colour, power=power, position=position,
                    direction=direction, radius=0.5 * float(light.angle), axis_u=axis_u)
    if kind == "AREA":
        shape = light.shape
        size_x = float(light.size) * scale[0]
        size_y = float(light.size_y if shape in ("RECTANGLE", "ELLIPSE") else light.size) * scale[1]
        if shape == "SQUARE" and not math.isclose(size_x, size_y):
            shape = "RECTANGLE"
        if shape == "DISK" and not math.isclose(size_x, size_y):
            shape = "ELLIPSE"
        if size_x <= 0 or size_y <= 0:
            notes.append(f"lamp '{name}': zero size, not baked")
            return None
        area = size_x * size_y * (math.pi / 4 if shape in ("DISK", "ELLIPSE") else 1.0)
        if not getattr(light, "normalize", True):
            power *= area  # measured: with Normalize off the energy is per square metre
        if float(getattr(light, "spread", math.pi)) < math.pi - 1e-6:
            notes.append(f"lamp '{name}': Spread {math.degrees(light.spread):.0f} deg baked as 180 deg (Lambertian)")
        return Lamp(name=name, kind="area", colour=colour, power=power, position=position,
                    direction=direction, shape=shape.lower(), size=(size_x, size_y), axis_u=axis_u)
    notes.append(f"lamp '{name}': light type {kind} not supported")
    return None


def read_lamps(view_layer: bpy.types.ViewLayer, depsgraph: bpy.types.Depsgraph, notes: list[str]) -> list[Lamp]:
    """The view layer's lights that light the render, as engine Lamps; others get a note."""
    lamps: list[Lamp] = []
    for obj in sorted((o for o in view_layer.objects if o.type == "LIGHT"), key=lambda o: o.name):
        reason = _lamp_skip_reason(obj, view_layer)
        if reason is not None:
            notes.append(f"lamp '{obj.name}': {reason}, not baked")
            continue
        lamp = lamp_from_light(obj.evaluated_get(depsgraph), obj.name, notes)
        if lamp is not None:
            lamps.append(lamp)
    return lamps


def _environment_mean(node: bpy.types.Node, notes: list[str]) -> np.ndarray | None:
    """Solid-angle mean colour of an equirectangular Environment Texture's image."""
    if node.image is None or node.projection != "EQUIRECTANGULAR":
        return None
    rgb = image_linear_rgb(node.image, notes)
    if rgb is None:
        return None
    rows = rgb.shape[0]
    latitude = (np.arange(rows) + 0.5) / rows * math.pi - math.pi / 2  # row 0 at the bottom
    weight = np.cos(latitude)
    return (rgb.mean(axis=1) * weight[:, None]).sum(axis=0) / weight.sum()


def read_world(scene: bpy.types.Scene, notes: list[str]) -> np.ndarray:
    """Sky radiance (3,) of the scene's world: Background Color x Strength (Blender's radiance units,
    the same as an Emission shader's), or a fallback with a note for worlds that are not uniform."""
    world = scene.world
    if world is None:
        return np.zeros(3)
    visibility = getattr(world, "cycles_visibility", None)
    if visibility is not None and not visibility.diffuse:
        notes.append(f"world '{world.name}': its Ray Visibility excludes Diffuse; no sky light")
        return np.zeros(3)
    fallback = np.array(world.color[:3], dtype=np.float64)
    tree = world.node_tree
    if tree is None:
        return np.clip(fallback, 0, None)
    out = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    if out is None:
        out = next((n for n in tree.nodes if n.type == "OUTPUT_WORLD"), None)
    found = _linked_node(out.inputs["Surface"]) if out is not None else None
    if found is None:
        return np.zeros(3)
    node = found[0]
    if node.type != "BACKGROUND":
        notes.append(f"world '{world.name}': shader {node.type} not understood; used its Viewport Display colour")
        return np.clip(fallback, 0, None)
    strength_socket = node.inputs["Strength"]
    if strength_socket.is_linked:
        notes.append(f"world '{world.name}': Background Strength is linked; used its value {strength_socket.default_value:.3g}")
    strength = float(strength_socket.default_value)
    colour_socket = node.inputs["Color"]
    colour = np.array(_socket_colour(colour_socket))
    if colour_socket.is_linked:
        source = _linked_node(colour_socket)
        mean = _environment_mean(source[0], notes) if source is not None and source[0].type == "TEX_ENVIRONMENT" else None
        if mean is not None:
            colour = mean
            notes.append(f"world '{world.name}': environment image '{source[0].image.name}' baked as a uniform sky "
                         f"of its mean colour {tuple(round(float(c), 4) for c in colour)}")
        else:
            colour = fallback
            notes.append(f"world '{world.name}': Background Color is a node graph (not uniform); "
                         f"baked as a uniform sky of its Viewport Display colour")
    return np.clip(np.nan_to_num(colour * strength), 0, None)


# --- objects ---------------------------------------------------------------------------------


def visible_mesh_objects(view_layer: bpy.types.ViewLayer) -> tuple[list[bpy.types.Object], list[str]]:
    """Visible mesh objects of the view layer, and the names of the hidden ones."""
    visible, hidden = [], []
    for obj in view_layer.objects:
        if obj is None or obj.type != "MESH":  # None: an object removed since the layer was last updated
            continue
        (visible if obj.visible_get(view_layer=view_layer) else hidden).append(obj)
    return visible, [o.name for o in hidden]


def scene_extent(view_layer: bpy.types.ViewLayer) -> tuple[float, float, SceneStats]:
    """Surface area and bounding-box diagonal, in world units, of the visible meshes (before
    modifiers, scaled by each object's transform), and what the pre-bake estimate needs of them
    (each face's area and the patch count, the lamps and whether the world shines): cheap enough
    to run while drawing the panel."""
    area, low, high = 0.0, np.full(3, np.inf), np.full(3, -np.inf)
    objects = []
    for obj in visible_mesh_objects(view_layer)[0]:
        mesh = obj.data
        if not len(mesh.polygons):
            continue
        local = np.empty(len(mesh.polygons))
        mesh.polygons.foreach_get("area", local)
        sizes = np.empty(len(mesh.polygons), dtype=np.int64)
        mesh.polygons.foreach_get("loop_total", sizes)
        matrix = np.array(obj.matrix_world)
        # Exact for uniform scale; a fair estimate otherwise.
        faces = local * abs(float(np.linalg.det(matrix[:3, :3]))) ** (2.0 / 3.0)
        area += float(faces.sum())
        objects.append(ObjectStats.of(faces, int(np.where(sizes <= 4, 1, sizes - 2).sum())))
        corners = np.array([list(c) for c in obj.bound_box]) @ matrix[:3, :3].T + matrix[:3, 3]
        low, high = np.minimum(low, corners.min(axis=0)), np.maximum(high, corners.max(axis=0))
    diagonal = float(np.linalg.norm(high - low)) if np.isfinite(low).all() else 0.0
    lamps = sum(1 for obj in view_layer.objects if obj is not None and obj.type == "LIGHT"
                and _lamp_skip_reason(obj, view_layer) is None)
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


def _loop_uv(mesh: bpy.types.Mesh, uv_map: str) -> tuple[np.ndarray | None, str]:
    """(L, 2) UVs of the named layer ("" = active render layer) and the layer's name; None if absent."""
    layer = mesh.uv_layers.get(uv_map) if uv_map else next((uv for uv in mesh.uv_layers if uv.active_render), None)
    if layer is None and not uv_map and len(mesh.uv_layers):
        layer = mesh.uv_layers[0]
    if layer is None:
        return None, uv_map
    uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    layer.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2).astype(np.float64), layer.name


def _textures_of_object(obj_name: str, eval_mesh: bpy.types.Mesh, slot_reads: list["MaterialRead"],
                        slot_of_patch: np.ndarray, loop_corners: np.ndarray, images: dict[str, np.ndarray | None],
                        notes: list[str]) -> tuple[dict, list[bool]]:
    """The Surface fields textures, material_uv, reflectance_texture and emission_texture (empty when no
    face is textured), and per slot whether its textures could not be mapped (no such UV map)."""
    textures: list[np.ndarray] = []
    index_of: dict[str, int] = {}
    patch_count = len(slot_of_patch)
    material_uv = np.zeros((patch_count, 4, 2))
    reflectance_texture = np.full(patch_count, -1, dtype=np.int64)
    emission_texture = np.full(patch_count, -1, dtype=np.int64)
    unmapped = [False] * len(slot_reads)
    uv_cache: dict[str, tuple[np.ndarray | None, str]] = {}
    for slot, read in enumerate(slot_reads):
        uses = [u for u in (read.reflectance_texture, read.emission_texture) if u is not None]
        if not uses:
            continue
        patches = np.flatnonzero(slot_of_patch == slot)
        if len(patches) == 0:
            continue
        uv_map = uses[0].uv_map
        if len(uses) == 2 and uses[1].uv_map != uv_map:
            notes.append(f"object '{obj_name}': slot {slot} reads its textures through two UV maps; "
                         f"the emission texture uses the Base Color's ('{uv_map or 'active render'}')")
        if uv_map not in uv_cache:
            uv_cache[uv_map] = _loop_uv(eval_mesh, uv_map)
        loop_uv, layer_name = uv_cache[uv_map]
        if loop_uv is None:
            notes.append(f"object '{obj_name}': no UV map '{uv_map or 'active render'}' for its textures; "
                         "used each texture's mean colour")
            unmapped[slot] = True
            continue
        corners = loop_corners[patches]
        material_uv[patches] = np.where((corners >= 0)[..., None], loop_uv[np.maximum(corners, 0)], 0.0)
        for use, target in ((read.reflectance_texture, reflectance_texture), (read.emission_texture, emission_texture)):
            if use is None:
                continue
            if use.image not in index_of:
                index_of[use.image] = len(textures)
                textures.append(images[use.image])
            target[patches] = index_of[use.image]
    fields = {}
    if textures:
        fields = dict(textures=textures, material_uv=material_uv,
                      reflectance_texture=reflectance_texture, emission_texture=emission_texture)
    return fields, unmapped


def _resolve_textures(read: MaterialRead, material_name: str, images: dict[str, np.ndarray | None],
                      notes: list[str]) -> tuple[MaterialRead, tuple[float, float, float]]:
    """Load the material's images (cached by name); a texture without pixels falls back to the
    Viewport Display colour. Also returns the material's mean reflectance (for the diffuse view)."""
    material = bpy.data.materials[material_name]
    for use in (read.reflectance_texture, read.emission_texture):
        if use is not None and use.image not in images:
            images[use.image] = image_linear_rgb(bpy.data.images[use.image], notes)
    reflectance = read.reflectance
    if read.reflectance_texture is not None and images[read.reflectance_texture.image] is None:
        notes.append(f"material '{material_name}': used its Viewport Display colour for the missing image")
        read = replace(read, reflectance=tuple(float(c) for c in np.clip(material.diffuse_color[:3], 0, 1)),
                       reflectance_texture=None)
        reflectance = read.reflectance
    elif read.reflectance_texture is not None:
        mean = images[read.reflectance_texture.image].reshape(-1, 3).mean(axis=0)
        reflectance = tuple(float(c) for c in np.clip(np.asarray(read.reflectance) * mean, 0, 1))
    if read.emission_texture is not None and images[read.emission_texture.image] is None:
        notes.append(f"material '{material_name}': emission image has no pixels; emission ignored")
        read = replace(read, emission=(0.0, 0.0, 0.0), emission_texture=None)
    return read, reflectance


def _flatten(read: MaterialRead, images: dict[str, np.ndarray | None]) -> MaterialRead:
    """The material with each texture replaced by its mean colour (faces without usable UVs)."""
    values = {}
    for flat, use in (("reflectance", read.reflectance_texture), ("emission", read.emission_texture)):
        value = np.asarray(getattr(read, flat))
        if use is not None:
            value = value * images[use.image].reshape(-1, 3).mean(axis=0)
        values[flat] = tuple(float(c) for c in value)
    return MaterialRead(tuple(float(c) for c in np.clip(values["reflectance"], 0, 1)), values["emission"])


def read_scene(context: bpy.types.Context) -> SceneRead:
    """Read every visible mesh object of the active view layer into an engine Scene, with the view
    layer's lamps and the world's light.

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
    material_cache: dict[str, tuple[MaterialRead, tuple[float, float, float]]] = {}
    images: dict[str, np.ndarray | None] = {}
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

        slot_reads: list[MaterialRead] = []
        for material in slot_materials:
            if material is None:
                slot_reads.append(MaterialRead(DEFAULT_REFLECTANCE, (0.0, 0.0, 0.0)))
                continue
            if material.name not in material_cache:
                material_cache[material.name] = _resolve_textures(read_material(material, notes), material.name,
                                                                  images, notes)
            slot_reads.append(material_cache[material.name][0])
        if any(m is None for m in slot_materials):
            notes.append(f"object '{obj.name}': empty material slot, its faces use grey {DEFAULT_REFLECTANCE[0]}")

        evaluated = obj.evaluated_get(depsgraph)
        eval_mesh = evaluated.to_mesh()
        try:
            if len(eval_mesh.polygons) != len(mesh.polygons) or len(eval_mesh.loops) != len(mesh.loops):
                skipped.append(f"object '{obj.name}': its modifiers change the topology "
                               "(apply them to bake it)")
                continue
            co, sizes, material_index, loop_vertex = _mesh_arrays(eval_mesh)
            matrix = np.array(evaluated.matrix_world, dtype=np.float64)
            starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
            polygons = [loop_vertex[s:s + n] for s, n in zip(starts, sizes)]
            corners, source = triangulate_polygons(polygons)
            # the same split over loop indices gives each patch corner's loop (for the material UVs)
            loop_corners, _ = triangulate_polygons([np.arange(s, s + n) for s, n in zip(starts, sizes)])
            # per-face materials: each face's slot (clamped like Blender does for out-of-range indices)
            slot_of_face = np.clip(material_index, 0, len(slot_reads) - 1)
            slot_of_patch = slot_of_face[source]
            texture_fields, unmapped = _textures_of_object(obj.name, eval_mesh, slot_reads, slot_of_patch,
                                                           loop_corners, images, notes)
        finally:
            evaluated.to_mesh_clear()
        meshes_used[mesh.name] = obj.name
        positions = co @ matrix[:3, :3].T + matrix[:3, 3]

        flat_reads = [_flatten(r, images) if bad else r for r, bad in zip(slot_reads, unmapped)]
        reflectance_table = np.array([m.reflectance for m in flat_reads], dtype=np.float64)
        emission_table = np.array([m.emission for m in flat_reads], dtype=np.float64)
        surfaces.append(Surface(
            name=obj.name,
            positions=positions,
            patch_corners=corners,
            reflectance=reflectance_table[slot_of_patch],
            emission=emission_table[slot_of_patch],
            patch_source=source,
            **texture_fields,
        ))
        reads.append(ObjectRead(
            object_name=obj.name,
            mesh_name=mesh.name,
            polygon_sizes=sizes.astype(np.int64),
            materials=[m.name if m is not None else None for m in slot_materials],
            reflectance_by_material={m.name: material_cache[m.name][1]
                                     for m in slot_materials if m is not None},
        ))
    if not surfaces:
        raise BakeInputError("nothing to bake: " + "; ".join(skipped))
    for line in skipped:
        log.info("skipped %s", line)
    lamps = read_lamps(view_layer, depsgraph, notes)
    sky = read_world(context.scene, notes)
    return SceneRead(scene=Scene(surfaces=surfaces, lamps=lamps, sky=sky), objects=reads, skipped=skipped,
                     notes=notes)
