"""What a baked material keeps of its own shading: everything but the diffuse lighting.

The lightmap holds the diffuse light (the bake's albedo rule: Base Color x (1 - Metallic) x
(1 - Transmission)); the material's specular, metal, transmission, coat and sheen keep answering
Blender's lamps and world, as a game engine pairs a lightmap with its specular lighting. This module
builds, next to the user's own nodes, a copy of the shading feeding the material's output with the
diffuse taken out, and the bake's group adds it to the lightmap's light (wiring.py). Every node it
adds carries the tag names.TAG = names.ROLE_SPECULAR and a name of its own, so a re-bake and Clear
find and remove exactly these.

How the diffuse lobe is taken out of a Principled BSDF. Its closures are, from the top: coat and
sheen layers, each dimming what lies under it by factors that do not depend on Base Color; under
them a metal lobe of weight metallic (its colour is Base Color, as F0), and of the rest a glass
lobe of weight transmission (tinted by Base Color) and an opaque dielectric: a specular layer over
the diffuse (and subsurface) lobe, whose colour is Base Color. So

    P(base, m, t) = m P(base, 1, 0) + (1 - m) [t P(base, 0, 1) + (1 - t) P(base, 0, 0)]

with every other input the same, and the opaque dielectric P(base, 0, 0) without its diffuse lobe is
P(black, 0, 0): a black Base Color removes the diffuse and subsurface lobes and nothing else (the
specular colour is Specular Tint, the coat's and sheen's their own tints). Blackening the Base
Color of the one node would also blacken the metal (F0) and the glass (its tint), which is why
there are up to three copies, mixed by the node's own metallic and transmission feeds:

    mix(mix(P(black, 0, 0), P(base, 0, 1), t), P(base, 1, 0), m)

A copy a constant metallic or transmission of 0 or 1 makes useless is left out (a plastic gets one
copy, a plain metal one). Each copy takes every input of the original, linked or set, except
Metallic, Transmission (fixed), Emission Strength (0: the bake's group adds the emission) and Alpha
(1: the lightmap's light is opaque). It is the same node type, so Cycles and EEVEE (every version
from 4.2, whatever sockets it has) shade it as they shade the user's.

The rest of the graph: Mix and Add Shader nodes are copied with the same factors; Diffuse BSDF,
Subsurface Scattering and Emission (the lightmap and the group stand for them), Transparent BSDF and
Holdout (the lightmap's light is opaque) contribute nothing; any other shader node (Glossy, Glass,
Refraction, Sheen, Translucent, Toon, Hair, Metallic...) is not diffuse and is used as it is, not
copied. Shading inside a node group is not copied: such a material keeps only its baked diffuse
light (the bake's note says so).
"""
from __future__ import annotations

import bpy

from . import names

PRINCIPLED = "ShaderNodeBsdfPrincipled"
NOTHING = {"BSDF_DIFFUSE", "SUBSURFACE_SCATTERING", "EMISSION", "BSDF_TRANSPARENT", "HOLDOUT"}
NODE_PREFIX = "Radiosity Specular"  # the added nodes' names: NODE_PREFIX + " " + a number


def ours(node: bpy.types.Node) -> bool:
    return node.get(names.TAG) == names.ROLE_SPECULAR


def remove(tree: bpy.types.NodeTree) -> None:
    for node in [n for n in tree.nodes if ours(n)]:
        tree.nodes.remove(node)


def _input(node: bpy.types.Node, *socket_names: str) -> bpy.types.NodeSocket | None:
    return next((node.inputs[n] for n in socket_names if n in node.inputs), None)


def _constant(socket: bpy.types.NodeSocket | None) -> float | None:
    """A factor's value when nothing drives it (clamped to [0, 1] as the BSDF clamps it), else None."""
    if socket is None:
        return 0.0
    if socket.is_linked:
        return None
    return min(max(float(socket.default_value), 0.0), 1.0)


class _Builder:
    """Adds the specular copy of one material's shading to its tree."""

    def __init__(self, tree: bpy.types.NodeTree, origin) -> None:
        self.tree = tree
        self.origin = origin  # where the new nodes go (beside the bake's group)
        self.count = 0
        self.group_shading = False  # some shading sat inside a node group: not copied

    def node(self, kind: str) -> bpy.types.Node:
        made = self.tree.nodes.new(kind)
        made[names.TAG] = names.ROLE_SPECULAR
        self.count += 1
        made.name = made.label = f"{NODE_PREFIX} {self.count}"
        made.location = (self.origin.x - 250 * (1 + self.count % 3), self.origin.y - 400 - 60 * self.count)
        made.hide = True
        return made

    def feed(self, source: bpy.types.NodeSocket, target: bpy.types.NodeSocket) -> None:
        """`target` takes what drives `source`: its link, or its value."""
        if source.is_linked:
            link = source.links[0]
            if link.is_valid and not link.is_muted:
                self.tree.links.new(link.from_socket, target)
                return
        if hasattr(source, "default_value") and hasattr(target, "default_value"):
            try:
                target.default_value = source.default_value
            except (TypeError, ValueError):  # a vector into a colour: its first components
                target.default_value = tuple(source.default_value)[:len(target.default_value)]

    def mix(self, factor: bpy.types.NodeSocket | float, first, second):
        """Mix Shader of two parts (None: nothing) by a factor socket or value."""
        if first is None and second is None:
            return None
        node = self.node("ShaderNodeMixShader")
        if isinstance(factor, float):
            node.inputs[0].default_value = factor
        else:
            self.feed(factor, node.inputs[0])
        for part, socket in ((first, node.inputs[1]), (second, node.inputs[2])):
            if part is not None:
                self.tree.links.new(part, socket)
        return node.outputs[0]

    def principled_copy(self, bsdf: bpy.types.Node, metallic: float, transmission: float, black_base: bool):
        copy = self.node(PRINCIPLED)
        for prop in ("distribution", "subsurface_method"):
            if hasattr(bsdf, prop):
                setattr(copy, prop, getattr(bsdf, prop))
        for source, target in zip(bsdf.inputs, copy.inputs):  # the same node type: the same sockets
            self.feed(source, target)
        fixed = {("Metallic",): metallic, ("Transmission Weight", "Transmission"): transmission,
                 ("Emission Strength",): 0.0, ("Alpha",): 1.0}
        for socket_names, value in fixed.items():
            socket = _input(copy, *socket_names)
            if socket is not None:
                for link in list(socket.links):
                    self.tree.links.remove(link)
                socket.default_value = value
        if black_base:
            base = copy.inputs["Base Color"]
            for link in list(base.links):
                self.tree.links.remove(link)
            base.default_value = (0.0, 0.0, 0.0, 1.0)
        return copy.outputs[0]

    def principled(self, bsdf: bpy.types.Node):
        metal_socket = _input(bsdf, "Metallic")
        glass_socket = _input(bsdf, "Transmission Weight", "Transmission")
        m, t = _constant(metal_socket), _constant(glass_socket)
        metal = self.principled_copy(bsdf, 1.0, 0.0, False) if m != 0.0 else None
        if m == 1.0:
            return metal
        glass = self.principled_copy(bsdf, 0.0, 1.0, False) if t != 0.0 else None
        opaque = self.principled_copy(bsdf, 0.0, 0.0, True) if t != 1.0 else None
        dielectric = glass if opaque is None else opaque if glass is None else self.mix(glass_socket, opaque, glass)
        return dielectric if metal is None else self.mix(metal_socket, dielectric, metal)

    def shading(self, socket: bpy.types.NodeSocket, depth: int = 0):
        """The copy of the shading that drives `socket` (an input), diffuse taken out; None: nothing."""
        links = [link for link in socket.links if link.is_valid and not link.is_muted]
        if not links or depth > 64:
            return None
        output = links[0].from_socket
        node = output.node
        if node.type == "REROUTE":
            return self.shading(node.inputs[0], depth + 1)
        if node.type == "GROUP":
            if node.node_tree is not None and node.node_tree.get(names.TAG) == names.ROLE_SHADER:
                return self.shading(node.inputs[0], depth + 1)  # an earlier bake's group: the shading under it
            self.group_shading = True
            return None
        if node.bl_idname == PRINCIPLED:
            return self.principled(node)
        if node.type in NOTHING:
            return None
        if node.type == "ADD_SHADER":
            first, second = self.shading(node.inputs[0], depth + 1), self.shading(node.inputs[1], depth + 1)
            if first is None or second is None:
                return first or second
            add = self.node("ShaderNodeAddShader")
            self.tree.links.new(first, add.inputs[0])
            self.tree.links.new(second, add.inputs[1])
            return add.outputs[0]
        if node.type == "MIX_SHADER":
            return self.mix(node.inputs[0], self.shading(node.inputs[1], depth + 1), self.shading(node.inputs[2], depth + 1))
        return output  # not diffuse: shaded as it is


def build(tree: bpy.types.NodeTree, shading: bpy.types.NodeSocket, origin) -> tuple[bpy.types.NodeSocket | None, bool]:
    """Replace this tree's specular copy by a new one of what drives the input `shading`; returns its
    output (None when the shading has nothing but diffuse light and emission) and whether some of the
    shading sat inside a node group and was left out."""
    remove(tree)
    builder = _Builder(tree, origin)
    return builder.shading(shading), builder.group_shading
