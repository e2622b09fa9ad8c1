"""Blender materials -> what the engine needs: diffuse reflectance and emitted exitance, flat or textured.

Diffuse albedo follows Principled BSDF the way Cycles splits it: base colour x (1 - metallic) x
(1 - transmission); specular, metal, sheen and coat bounce no light in the bake (the baked material keeps
their own shading, specular.py). A material's graph is followed
through reroutes and node groups (emission inside a group is found). Images are decoded here too.
Everything only reads.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import bpy
import numpy as np

from . import names

DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)  # Cycles renders a mesh (or face) without material in this grey
PRINCIPLED_NOTE = ("Principled BSDF: diffuse albedo is base colour x (1 - metallic) x (1 - transmission); "
                   "specular, metal, sheen and coat bounce no light (the baked material keeps their shading)")


@dataclass
class TextureUse:
    """An Image Texture node driving a colour input: the image and the UV map it reads ("" = the mesh's
    active render UV map)."""

    image: str
    uv_map: str


@dataclass
class MaterialRead:
    """What the engine needs from one material: diffuse reflectance and emitted exitance (W/m^2),
    each flat or a flat factor times an image texture (reflectance 1 and the texture, for instance).

    albedo_node / emission_node: the top-level node whose colour sockets gave the albedo / the
    emission (so the bake's wiring can read the same sockets), or None when they came from inside a
    group, from several nodes, or from a fallback.
    """

    reflectance: tuple[float, float, float]
    emission: tuple[float, float, float]
    reflectance_texture: TextureUse | None = None
    emission_texture: TextureUse | None = None
    albedo_node: str | None = None
    emission_node: str | None = None


GREY = MaterialRead(DEFAULT_REFLECTANCE, (0.0, 0.0, 0.0))

# --- images ----------------------------------------------------------------------------------

MAX_TEXTURE_SIDE = 1024  # larger images are box-filtered down (the element spacing is far coarser)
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


# --- following a node graph ------------------------------------------------------------------
#
# A socket is resolved to what really feeds it: through reroutes, into node groups (a Group node's
# output continues at the matching input of its tree's Group Output) and back out of them (a Group
# Input continues at the outer Group node's matching input). `path` is the stack of Group nodes
# entered. The result is the output socket of a real node, or the unlinked input whose value applies.

Path = tuple  # of Group nodes entered, outermost first


def _group_output(tree: bpy.types.NodeTree) -> bpy.types.Node | None:
    outputs = [n for n in tree.nodes if n.type == "GROUP_OUTPUT"]
    return next((n for n in outputs if n.is_active_output), outputs[0] if outputs else None)


def resolve(socket: bpy.types.NodeSocket, path: Path = ()) -> tuple[bpy.types.NodeSocket, Path]:
    for _ in range(256):
        if socket.is_output:
            node = socket.node
            if node.type == "REROUTE":
                socket = node.inputs[0]
                continue
            if node.type == "GROUP" and node.node_tree is not None and \
                    node.node_tree.get(names.TAG) != names.ROLE_SHADER:  # an earlier bake's group stays whole
                out = _group_output(node.node_tree)
                inner = next((s for s in out.inputs if s.identifier == socket.identifier), None) if out else None
                if inner is None:
                    return socket, path
                socket, path = inner, path + (node,)
                continue
            if node.type == "GROUP_INPUT" and path:
                outer = path[-1]
                socket = next((s for s in outer.inputs if s.identifier == socket.identifier), socket)
                path = path[:-1]
                continue
            return socket, path
        links = [link for link in socket.links if link.is_valid and not link.is_muted]
        if not links:
            return socket, path
        socket = links[0].from_socket
    return socket, path


def _socket_colour(socket: bpy.types.NodeSocket) -> np.ndarray:
    value = socket.default_value
    if isinstance(value, float):
        return np.full(3, float(value))
    return np.array([float(value[0]), float(value[1]), float(value[2])])


def _texture_use(output: bpy.types.NodeSocket, path: Path, material: bpy.types.Material,
                 notes: list[str]) -> TextureUse | None:
    """The image texture whose Color output this is, or None if it is anything else."""
    node = output.node
    if node.type != "TEX_IMAGE" or output.identifier != "Color" or node.image is None or node.projection != "FLAT":
        return None
    if node.extension != "REPEAT":
        notes.append(f"material '{material.name}': image '{node.image.name}' extension {node.extension} "
                     "read as REPEAT")
    source, source_path = resolve(node.inputs["Vector"], path)
    if source.is_output and source.node.type == "MAPPING":
        notes.append(f"material '{material.name}': Mapping node before image '{node.image.name}' ignored")
        source, source_path = resolve(source.node.inputs["Vector"], source_path)
    if not source.is_output:
        return TextureUse(node.image.name, "")
    if source.node.type == "UVMAP":
        return TextureUse(node.image.name, source.node.uv_map)
    if source.node.type == "TEX_COORD" and source.identifier == "UV":
        return TextureUse(node.image.name, "")
    return None  # generated, object, ... coordinates: not a UV lookup


def _colour_input(socket: bpy.types.NodeSocket, path: Path, material: bpy.types.Material,
                  notes: list[str]) -> tuple[np.ndarray, TextureUse | None] | None:
    """A colour socket's value: (flat, None) unlinked, ((1,1,1), texture) from an image, None otherwise."""
    source, source_path = resolve(socket, path)
    if not source.is_output:
        return _socket_colour(source), None
    texture = _texture_use(source, source_path, material, notes)
    if texture is not None:
        return np.ones(3), texture
    return None


def _float_input(socket: bpy.types.NodeSocket | None, path: Path, material: bpy.types.Material,
                 notes: list[str], what: str, default: float) -> float:
    """A float socket's value; a linked one is read as its own value, with a note."""
    if socket is None:
        return default
    source, _ = resolve(socket, path)
    if source.is_output:
        value = float(socket.default_value)
        notes.append(f"material '{material.name}': {what} is linked to a node graph; used its value {value:.3g}")
        return value
    return float(source.default_value)


# A shader's terms: flat reflectance, flat emitted radiance, and the textures multiplying them.
Terms = tuple[np.ndarray, np.ndarray, "TextureUse | None", "TextureUse | None"]
NONE_TERMS: Terms = (np.zeros(3), np.zeros(3), None, None)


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


def _input(node: bpy.types.Node, *names: str) -> bpy.types.NodeSocket | None:
    return next((node.inputs[n] for n in names if n in node.inputs), None)


class _Reader:
    """Reads one material's shader graph; `origins` records which top-level node gave what."""

    def __init__(self, material: bpy.types.Material, notes: list[str]) -> None:
        self.material = material
        self.notes = notes
        self.origins: dict[str, list[str]] = {"albedo": [], "emission": []}
        self.principled = False
        self.weighted = False  # some shader reached through a partial mix: its sockets are not the whole colour

    def _origin(self, kind: str, node: bpy.types.Node, path: Path) -> None:
        self.origins[kind].append(node.name if not path else "")

    def emission(self, colour: bpy.types.NodeSocket, strength: bpy.types.NodeSocket, node, path) -> tuple:
        found = _colour_input(colour, path, self.material, self.notes)
        strength_source, _ = resolve(strength, path)
        if found is None or strength_source.is_output:
            self.notes.append(f"material '{self.material.name}': emission of '{node.name}' is linked to a node "
                              "graph; emission ignored")
            return np.zeros(3), None
        flat = found[0] * float(strength_source.default_value)
        if not flat.any():
            return flat, None
        self._origin("emission", node, path)
        return flat, found[1]

    def albedo(self, colour: bpy.types.NodeSocket, node, path, factor: float) -> tuple:
        found = _colour_input(colour, path, self.material, self.notes)
        if found is None:
            flat = np.array(self.material.diffuse_color[:3], dtype=np.float64)
            self.notes.append(f"material '{self.material.name}': colour of '{node.name}' is linked to a node "
                              f"graph; used its Viewport Display colour {tuple(round(c, 3) for c in flat)}")
            return flat * factor, None
        self._origin("albedo", node, path)
        return found[0] * factor, found[1]

    def terms(self, socket: bpy.types.NodeSocket | None, path: Path = (), depth: int = 0) -> Terms | None:
        """Terms of the shader feeding `socket`, or None if not understood."""
        if socket is None or depth > 64:
            return NONE_TERMS
        source, path = resolve(socket, path)
        if not source.is_output:
            return NONE_TERMS
        node = source.node
        if node.type == "GROUP" and node.node_tree is not None and node.node_tree.get(names.TAG) == names.ROLE_SHADER:
            return self.terms(node.inputs[0], path, depth + 1)  # an earlier bake's group: the original shading
        kind = node.type
        if kind == "BSDF_PRINCIPLED":
            self.principled = True
            metallic = _float_input(_input(node, "Metallic"), path, self.material, self.notes, "Metallic", 0.0)
            transmission = _float_input(_input(node, "Transmission Weight", "Transmission"), path, self.material,
                                        self.notes, "Transmission", 0.0)
            factor = (1.0 - min(max(metallic, 0.0), 1.0)) * (1.0 - min(max(transmission, 0.0), 1.0))
            reflectance, texture = self.albedo(node.inputs["Base Color"], node, path, factor)
            emission, emission_texture = self.emission(_input(node, "Emission Color", "Emission"),
                                                       node.inputs["Emission Strength"], node, path)
            return reflectance, emission, texture, emission_texture
        if kind == "BSDF_DIFFUSE":
            reflectance, texture = self.albedo(node.inputs["Color"], node, path, 1.0)
            return reflectance, np.zeros(3), texture, None
        if kind == "EMISSION":
            emission, texture = self.emission(node.inputs["Color"], node.inputs["Strength"], node, path)
            return np.zeros(3), emission, None, texture
        if kind == "ADD_SHADER":
            first = self.terms(node.inputs[0], path, depth + 1)
            second = self.terms(node.inputs[1], path, depth + 1)
            if first is None or second is None:
                return None
            return _combine(first, second, (1.0, 1.0))
        if kind == "MIX_SHADER":
            fac_source, _ = resolve(node.inputs[0], path)
            if fac_source.is_output:
                return None
            fac = float(fac_source.default_value)
            first = self.terms(node.inputs[1], path, depth + 1)
            second = self.terms(node.inputs[2], path, depth + 1)
            if first is None or second is None:
                return None
            if fac <= 0.0:
                return first
            if fac >= 1.0:
                return second
            self.weighted = True
            return _combine(first, second, (1.0 - fac, fac))
        return None


def material_tree(material: bpy.types.Material) -> bpy.types.NodeTree | None:
    """The node tree Cycles renders the material with, or None (before 5.0 a material can have its
    nodes switched off; 5.0 always uses them and deprecates `use_nodes`)."""
    if bpy.app.version < (5, 0, 0) and not material.use_nodes:
        return None
    return material.node_tree


def output_node(tree: bpy.types.NodeTree) -> bpy.types.Node | None:
    """The Material Output that Cycles renders (falls back to any output)."""
    node = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    if node is None:
        node = next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"), None)
    return node


def _uses_normal_maps(tree: bpy.types.NodeTree, seen: set | None = None) -> bool:
    seen = set() if seen is None else seen
    if tree.name in seen:
        return False
    seen.add(tree.name)
    for node in tree.nodes:
        if node.type in ("NORMAL_MAP", "BUMP", "DISPLACEMENT", "VECTOR_DISPLACEMENT") and \
                any(output.is_linked for output in node.outputs):
            return True
        if node.type == "GROUP" and node.node_tree is not None and _uses_normal_maps(node.node_tree, seen):
            return True
    return False


def read_material(material: bpy.types.Material, notes: list[str]) -> MaterialRead:
    """Reflectance and exitance (pi x Blender's emitted radiance) of a material, each flat or times
    an image texture when the colour input is wired from an Image Texture node."""
    terms = None
    tree = material_tree(material)
    reader = _Reader(material, notes)
    if tree is not None:
        out = output_node(tree)
        if out is not None:
            terms = reader.terms(out.inputs["Surface"])
        if _uses_normal_maps(tree):
            notes.append(f"material '{material.name}': normal and bump maps are not simulated (the bake uses "
                         "the mesh's shading normals)")
    if terms is None:
        notes.append(f"material '{material.name}': shader not understood (only Principled BSDF, Diffuse BSDF, "
                     "Emission, Add and Mix Shader, with plain or image-texture colours, also inside node "
                     "groups, are read); used its Viewport Display colour")
        terms = (np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3), None, None)
        reader.origins = {"albedo": [], "emission": []}
    if reader.principled and PRINCIPLED_NOTE not in notes:
        notes.append(PRINCIPLED_NOTE)
    reflectance = np.clip(np.nan_to_num(terms[0]), 0.0, 1.0)
    emission = np.maximum(np.nan_to_num(terms[1]), 0.0) * math.pi

    def single(kind: str) -> str | None:
        found = reader.origins[kind]
        return found[0] if len(found) == 1 and found[0] and not reader.weighted else None

    return MaterialRead(tuple(float(c) for c in reflectance), tuple(float(c) for c in emission),
                        terms[2] if reflectance.any() else None, terms[3] if emission.any() else None,
                        albedo_node=single("albedo"), emission_node=single("emission"))


def resolve_textures(read: MaterialRead, material: bpy.types.Material, images: dict[str, np.ndarray | None],
                     notes: list[str]) -> tuple[MaterialRead, tuple[float, float, float]]:
    """Load the material's images (cached by name); a texture without pixels falls back to the
    Viewport Display colour. Also returns the material's mean reflectance (for the diffuse view)."""
    for use in (read.reflectance_texture, read.emission_texture):
        if use is not None and use.image not in images:
            images[use.image] = image_linear_rgb(bpy.data.images[use.image], notes)
    reflectance = read.reflectance
    if read.reflectance_texture is not None and images[read.reflectance_texture.image] is None:
        notes.append(f"material '{material.name}': used its Viewport Display colour for the missing image")
        read = replace(read, reflectance=tuple(float(c) for c in np.clip(material.diffuse_color[:3], 0, 1)),
                       reflectance_texture=None)
        reflectance = read.reflectance
    elif read.reflectance_texture is not None:
        mean = images[read.reflectance_texture.image].reshape(-1, 3).mean(axis=0)
        reflectance = tuple(float(c) for c in np.clip(np.asarray(read.reflectance) * mean, 0, 1))
    if read.emission_texture is not None and images[read.emission_texture.image] is None:
        notes.append(f"material '{material.name}': emission image has no pixels; emission ignored")
        read = replace(read, emission=(0.0, 0.0, 0.0), emission_texture=None)
    return read, reflectance


def flatten(read: MaterialRead, images: dict[str, np.ndarray | None]) -> MaterialRead:
    """The material with each texture replaced by its mean colour (faces without usable UVs)."""
    values = {}
    for flat, use in (("reflectance", read.reflectance_texture), ("emission", read.emission_texture)):
        value = np.asarray(getattr(read, flat))
        if use is not None:
            value = value * images[use.image].reshape(-1, 3).mean(axis=0)
        values[flat] = tuple(float(c) for c in value)
    return replace(read, reflectance=tuple(float(c) for c in np.clip(values["reflectance"], 0, 1)),
                   emission=values["emission"], reflectance_texture=None, emission_texture=None)
