"""The node groups a bake adds, and how a material is wired to show the bake (and unwired by Clear).

Two groups per file, found by their tag (names.py):

- The writer (Geometry Nodes), run by a modifier appended at the end of each baked object's stack:
  it copies the object's lightmap coordinates onto its own mesh (instances it holds are left alone), stored as the vertex positions (u, v, 0) of a hidden
  carrier mesh, onto the evaluated mesh's face corners by corner index, as the corner attribute
  (u, v, id). When the evaluated mesh no longer has the corner count it was baked with (the stack or
  the mesh changed since), it stores (0, 0, 0): the material then shows its own shading instead of
  someone else's light. The user's modifiers are never applied or changed.
- The shader group, one Group node per material between the original shading and the output:
    atlas coordinate = (u, v) + the Instancer attribute COPY's (du, dv): a collection instancer
    holds its copies' rectangle offset; Cycles falls back to the object's own COPY when the object
    is not instanced, or its instancer lacks COPY (checked with Cycles renders in bpy 5.0; EEVEE's draw
    code states that its object-attribute lookup mirrors Cycles', not rendered here: no GPU). So every
    object able to instance others gets a COPY that lets no copy show its source's light.
    shown = the object's id matches the attribute's and COPY's code allows it (the object's own id,
    or "every object I instance"); particle and geometry-nodes copies, objects baked no more and
    objects that were never baked fail the test and keep their own shading.
    store irradiance: lightmap x albedo (the Base Color feed x (1 - metallic) x (1 - transmission))
    + the material's emission; store radiosity: the lightmap as is. Either way, plus the material's
    own shading with its diffuse lobe taken out (specular.py), fed to the group's Specular input:
    the lightmap replaces the diffuse lighting only.
"""
from __future__ import annotations

import secrets

import bpy
import numpy as np

from . import names, specular
from .scene_materials import MaterialRead, material_tree, output_node

# --- finding what is ours -----------------------------------------------------------------------


def tagged(collection, role: str) -> list:
    return [item for item in collection if item.get(names.TAG) == role]


def our_group(role: str) -> bpy.types.NodeTree | None:
    found = tagged(bpy.data.node_groups, role)
    return found[0] if found else None


def is_our_modifier(modifier: bpy.types.Modifier) -> bool:
    return modifier.type == "NODES" and modifier.node_group is not None and \
        modifier.node_group.get(names.TAG) == names.ROLE_WRITER


def our_nodes(tree: bpy.types.NodeTree) -> list[bpy.types.Node]:
    return [n for n in tree.nodes if n.type == "GROUP" and n.node_tree is not None
            and n.node_tree.get(names.TAG) == names.ROLE_SHADER]


# --- the writer group -----------------------------------------------------------------------------


def _attribute_name() -> str:
    """A corner attribute name no mesh in the file uses."""
    used = {a.name for mesh in bpy.data.meshes for a in mesh.attributes}
    while True:
        name = names.ATTRIBUTE_PREFIX + secrets.token_hex(4)
        if name not in used:
            return name


def _socket(tree, name: str, in_out: str, kind: str):
    return tree.interface.new_socket(name, in_out=in_out, socket_type=kind)


def writer_group() -> bpy.types.NodeTree:
    tree = our_group(names.ROLE_WRITER)
    if tree is not None:
        return tree
    tree = bpy.data.node_groups.new(names.WRITER_GROUP, "GeometryNodeTree")
    tree[names.TAG] = names.ROLE_WRITER
    tree[names.ATTRIBUTE_KEY] = _attribute_name()
    _socket(tree, "Geometry", "INPUT", "NodeSocketGeometry")
    _socket(tree, "Geometry", "OUTPUT", "NodeSocketGeometry")
    _socket(tree, "Carrier", "INPUT", "NodeSocketObject")
    _socket(tree, "Id", "INPUT", "NodeSocketFloat")
    _socket(tree, "Corners", "INPUT", "NodeSocketInt")
    n, link = tree.nodes, tree.links.new
    group_in, group_out = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    info = n.new("GeometryNodeObjectInfo")
    info.transform_space = "ORIGINAL"
    link(group_in.outputs["Carrier"], info.inputs["Object"])
    sample = n.new("GeometryNodeSampleIndex")
    sample.data_type, sample.domain = "FLOAT_VECTOR", "POINT"
    link(info.outputs["Geometry"], sample.inputs["Geometry"])
    link(n.new("GeometryNodeInputPosition").outputs[0], sample.inputs["Value"])
    link(n.new("GeometryNodeInputIndex").outputs[0], sample.inputs["Index"])  # the corner's index
    size = n.new("GeometryNodeAttributeDomainSize")
    size.component = "MESH"
    link(group_in.outputs["Geometry"], size.inputs[0])
    same = n.new("FunctionNodeCompare")
    same.data_type, same.operation = "INT", "EQUAL"
    link(size.outputs["Face Corner Count"], same.inputs[2])
    link(group_in.outputs["Corners"], same.inputs[3])
    with_id = n.new("ShaderNodeCombineXYZ")
    link(group_in.outputs["Id"], with_id.inputs["Z"])
    value = n.new("ShaderNodeVectorMath")
    value.operation = "ADD"
    link(sample.outputs[0], value.inputs[0])
    link(with_id.outputs[0], value.inputs[1])
    switch = n.new("GeometryNodeSwitch")
    switch.input_type = "VECTOR"
    link(same.outputs[0], switch.inputs["Switch"])
    link(value.outputs[0], switch.inputs["True"])
    # only the object's own mesh: instances it holds keep their source's geometry untouched
    parts = n.new("GeometryNodeSeparateComponents")
    link(group_in.outputs["Geometry"], parts.inputs[0])
    store = n.new("GeometryNodeStoreNamedAttribute")
    store.data_type, store.domain = "FLOAT_VECTOR", "CORNER"
    store.inputs["Name"].default_value = tree[names.ATTRIBUTE_KEY]
    link(parts.outputs["Mesh"], store.inputs["Geometry"])
    link(switch.outputs[0], store.inputs["Value"])
    join = n.new("GeometryNodeJoinGeometry")
    link(store.outputs[0], join.inputs[0])
    for name in ("Curve", "Point Cloud", "Volume", "Instances", "Grease Pencil"):
        if name in parts.outputs:
            link(parts.outputs[name], join.inputs[0])
    link(join.outputs[0], group_out.inputs[0])
    return tree


def writer_inputs(tree: bpy.types.NodeTree) -> dict[str, str]:
    """Input name -> the identifier a modifier's settings are keyed by."""
    return {item.name: item.identifier for item in tree.interface.items_tree
            if getattr(item, "in_out", "") == "INPUT"}


# --- the shader group -----------------------------------------------------------------------------


SHADER_INPUTS = ("Shader", "Albedo", "Metallic", "Transmission", "Emission", "Emission Strength", "Diffuse", "Specular")


def shader_group(image: bpy.types.Image, attribute: str) -> bpy.types.NodeTree:
    tree = our_group(names.ROLE_SHADER)
    if tree is None:
        tree = _build_shader_group()
    elif [item.name for item in tree.interface.items_tree if getattr(item, "in_out", "") == "INPUT"] != list(SHADER_INPUTS):
        tree = _upgrade(tree)
    tree.nodes[names.IMAGE_NODE].image = image
    tree.nodes["Lightmap Coordinates"].attribute_name = attribute
    return tree


def _upgrade(old: bpy.types.NodeTree) -> bpy.types.NodeTree:
    """A group an earlier version of the extension made (other inputs): a new one takes its place in
    every material, each link kept by its socket's name."""
    new = _build_shader_group()
    for material in bpy.data.materials:
        tree = material.node_tree
        for node in [n for n in tree.nodes if n.type == "GROUP" and n.node_tree == old] if tree is not None else []:
            ins = [(link.from_socket, link.to_socket.name) for link in tree.links if link.to_node == node]
            outs = [(link.from_socket.name, link.to_socket) for link in tree.links if link.from_node == node]
            values = {s.name: s.default_value for s in node.inputs if hasattr(s, "default_value") and not s.is_linked}
            node.node_tree = new
            for name, value in values.items():
                if name in node.inputs:
                    node.inputs[name].default_value = value
            for source, name in ins:
                if name in node.inputs:
                    tree.links.new(source, node.inputs[name])
            for name, target in outs:
                tree.links.new(node.outputs[name], target)
    for name in (names.VALUE_SHOW_BAKE, names.VALUE_SHOW_DIFFUSE, names.VALUE_STORE):
        new.nodes[name].outputs[0].default_value = old.nodes[name].outputs[0].default_value
    name = old.name
    bpy.data.node_groups.remove(old)
    new.name = name
    return new


def _build_shader_group() -> bpy.types.NodeTree:
    tree = bpy.data.node_groups.new(names.SHADER_GROUP, "ShaderNodeTree")
    tree[names.TAG] = names.ROLE_SHADER
    for name, kind, default in (("Shader", "NodeSocketShader", None), ("Albedo", "NodeSocketColor", (0.8, 0.8, 0.8, 1)),
                                ("Metallic", "NodeSocketFloat", 0.0), ("Transmission", "NodeSocketFloat", 0.0),
                                ("Emission", "NodeSocketColor", (0, 0, 0, 1)), ("Emission Strength", "NodeSocketFloat", 1.0),
                                ("Diffuse", "NodeSocketColor", (0.8, 0.8, 0.8, 1)), ("Specular", "NodeSocketShader", None)):
        socket = _socket(tree, name, "INPUT", kind)
        if default is not None:
            socket.default_value = default
    _socket(tree, "Shader", "OUTPUT", "NodeSocketShader")
    n, link = tree.nodes, tree.links.new
    group_in, group_out = n.new("NodeGroupInput"), n.new("NodeGroupOutput")

    def math(operation: str, a, b, c=None):
        node = n.new("ShaderNodeMath")
        node.operation = operation
        for index, value in enumerate((a, b, c)):
            if value is None:
                continue
            if isinstance(value, (int, float)):
                node.inputs[index].default_value = float(value)
            else:
                link(value, node.inputs[index])
        return node.outputs[0]

    def vector(operation: str, a, b=None, scale=None):
        node = n.new("ShaderNodeVectorMath")
        node.operation = operation
        link(a, node.inputs[0])
        if b is not None:
            link(b, node.inputs[1])
        if scale is not None:
            link(scale, node.inputs[3])
        return node.outputs[0]

    def attribute(name: str, kind: str, attribute_name: str):
        node = n.new("ShaderNodeAttribute")
        node.name = node.label = name
        node.attribute_type, node.attribute_name = kind, attribute_name
        return node

    def value(name: str, default: float):
        node = n.new("ShaderNodeValue")
        node.name = node.label = name
        node.outputs[0].default_value = default
        return node.outputs[0]

    coordinates = n.new("ShaderNodeSeparateXYZ")
    link(attribute("Lightmap Coordinates", "GEOMETRY", "").outputs["Vector"], coordinates.inputs[0])
    copy = n.new("ShaderNodeSeparateXYZ")
    link(attribute("Copy", "INSTANCER", names.COPY).outputs["Vector"], copy.inputs[0])
    own_id = attribute("Object Id", "OBJECT", names.OBJECT_ID).outputs["Fac"]
    uv = n.new("ShaderNodeCombineXYZ")
    link(math("ADD", coordinates.outputs["X"], copy.outputs["X"]), uv.inputs["X"])
    link(math("ADD", coordinates.outputs["Y"], copy.outputs["Y"]), uv.inputs["Y"])
    texture = n.new("ShaderNodeTexImage")
    texture.name = texture.label = names.IMAGE_NODE
    texture.interpolation, texture.extension = "Linear", "EXTEND"
    link(uv.outputs[0], texture.inputs["Vector"])
    # shown: baked coordinates (id >= 1) of this very object, and a copy code that lets it use them
    baked = math("GREATER_THAN", coordinates.outputs["Z"], 0.5)
    mine = math("COMPARE", coordinates.outputs["Z"], own_id, 0.25)
    allowed = math("MAXIMUM", math("COMPARE", copy.outputs["Z"], own_id, 0.25),
                   math("COMPARE", copy.outputs["Z"], names.COPY_ALL_INSTANCED, 0.25))
    shown = math("MULTIPLY", math("MULTIPLY", baked, mine), allowed)
    # irradiance x albedo + emission, or the texel as is
    albedo = vector("SCALE", group_in.outputs["Albedo"],
                    scale=math("MULTIPLY", math("SUBTRACT", 1.0, group_in.outputs["Metallic"]),
                               math("SUBTRACT", 1.0, group_in.outputs["Transmission"])))
    emission = vector("SCALE", group_in.outputs["Emission"], scale=group_in.outputs["Emission Strength"])
    irradiance = vector("ADD", vector("MULTIPLY", texture.outputs["Color"], albedo), emission)
    store = value(names.VALUE_STORE, 1.0)
    texel = vector("ADD", texture.outputs["Color"],
                   vector("SCALE", vector("SUBTRACT", irradiance, texture.outputs["Color"]), scale=store))
    baked_emission = n.new("ShaderNodeEmission")
    link(texel, baked_emission.inputs["Color"])
    baked_emission.inputs["Strength"].default_value = 1.0
    baked = n.new("ShaderNodeAddShader")  # the lightmap's light and the material's own specular response
    link(baked_emission.outputs[0], baked.inputs[0])
    link(group_in.outputs["Specular"], baked.inputs[1])
    flat = n.new("ShaderNodeEmission")
    link(group_in.outputs["Diffuse"], flat.inputs["Color"])
    flat.inputs["Strength"].default_value = 1.0
    view = n.new("ShaderNodeMixShader")
    link(value(names.VALUE_SHOW_DIFFUSE, 0.0), view.inputs[0])
    link(baked.outputs[0], view.inputs[1])
    link(flat.outputs[0], view.inputs[2])
    switch = n.new("ShaderNodeMixShader")
    link(math("MULTIPLY", value(names.VALUE_SHOW_BAKE, 1.0), shown), switch.inputs[0])
    link(group_in.outputs["Shader"], switch.inputs[1])
    link(view.outputs[0], switch.inputs[2])
    link(switch.outputs[0], group_out.inputs[0])
    return tree


def set_group_value(name: str, value: float) -> None:
    tree = our_group(names.ROLE_SHADER)
    if tree is not None and name in tree.nodes:
        tree.nodes[name].outputs[0].default_value = float(value)


# --- materials ------------------------------------------------------------------------------------


def _feed(tree, source: bpy.types.Node | None, socket_names: tuple[str, ...], target: bpy.types.NodeSocket,
          value) -> None:
    """Link `target` from what feeds the source node's socket, or set it to that socket's value
    (or `value` when there is no source node)."""
    for link in list(target.links):
        tree.links.remove(link)
    socket = next((source.inputs[n] for n in socket_names if n in source.inputs), None) if source is not None else None
    if socket is not None and socket.is_linked:
        tree.links.new(socket.links[0].from_socket, target)
        return
    if socket is not None:
        value = socket.default_value
    if isinstance(value, (int, float)):
        target.default_value = float(value)
    else:
        values = [float(c) for c in value][:3]
        target.default_value = (*values, 1.0)


def wire_material(material: bpy.types.Material, group: bpy.types.NodeTree, read: MaterialRead,
                  mean_reflectance: tuple[float, float, float]) -> bool:
    """Put (or update) the bake's Group node between the material's shading and its output, and the
    copy of the shading's specular response beside it. Returns whether some of the shading sits in
    a node group the copy leaves out."""
    record = material[names.TAG].to_dict() if hasattr(material.get(names.TAG), "to_dict") else {}
    record.setdefault("output", "")
    record.setdefault("use_nodes", True)
    if material_tree(material) is None:
        record["use_nodes"] = False
        material.use_nodes = True  # before 5.0 only
    tree = material.node_tree
    out = output_node(tree)
    if out is None:
        out = tree.nodes.new("ShaderNodeOutputMaterial")
        out.name = out.label = names.NODE_OUTPUT
        record["output"] = out.name
    surface = out.inputs["Surface"]
    mine = our_nodes(tree)
    node = mine[0] if mine else None
    for extra in mine[1:]:
        _unwire_node(tree, extra)
    if node is None:
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = group
        node.name = node.label = names.NODE_GROUP_INSTANCE
        node.location = (out.location.x - 250, out.location.y - 250)
    if not (surface.is_linked and surface.links[0].from_node == node):
        if surface.is_linked:
            tree.links.new(surface.links[0].from_socket, node.inputs["Shader"])
        tree.links.new(node.outputs["Shader"], surface)
    albedo = tree.nodes.get(read.albedo_node) if read.albedo_node else None
    emitter = tree.nodes.get(read.emission_node) if read.emission_node else None
    # without a top-level shader to read from, the albedo is the material's mean (a texture's mean too)
    _feed(tree, albedo, ("Base Color", "Color"), node.inputs["Albedo"], mean_reflectance)
    principled = albedo if albedo is not None and albedo.type == "BSDF_PRINCIPLED" else None
    _feed(tree, principled, ("Metallic",), node.inputs["Metallic"], 0.0)
    _feed(tree, principled, ("Transmission Weight", "Transmission"), node.inputs["Transmission"], 0.0)
    _feed(tree, emitter, ("Emission Color", "Color"), node.inputs["Emission"],
          np.asarray(read.emission) / np.pi if emitter is None else (0, 0, 0))
    _feed(tree, emitter, ("Emission Strength", "Strength"), node.inputs["Emission Strength"], 1.0)
    node.inputs["Diffuse"].default_value = (*mean_reflectance, 1.0)
    kept, in_group = specular.build(tree, node.inputs["Shader"], node.location)
    for link in list(node.inputs["Specular"].links):
        tree.links.remove(link)
    if kept is not None:
        tree.links.new(kept, node.inputs["Specular"])
    if not _emits(tree, read):
        # The lightmap's light is an Emission shader, which Cycles would sample as a light from every
        # baked surface, at the expense of the lamps and the world: the specular copies' noise was
        # 4.5x Cycles' own on a metal sphere. This material's own shading emits nothing, so no
        # sampling of its emission is lost in the Original view; Clear puts the setting back.
        if "emission_sampling" not in record:
            # before 5.0, reading material.cycles stores Cycles' settings in the material's custom
            # properties: Clear takes that group out again if the bake made it
            record["cycles_group"] = "cycles" in material.keys()
            record["emission_sampling"] = material.cycles.emission_sampling
        material.cycles.emission_sampling = "NONE"
    material[names.TAG] = record
    return in_group


def _emits(tree: bpy.types.NodeTree, read: MaterialRead) -> bool:
    """The material's own shading may emit light: the bake read some, or an Emission shader or a
    Principled BSDF with an emission strength is in its tree (the bake may not have understood it)."""
    if any(c > 0 for c in read.emission) or read.emission_texture is not None:
        return True
    for candidate in tree.nodes:
        if specular.ours(candidate):
            continue
        strength = candidate.inputs.get("Emission Strength") if candidate.bl_idname == specular.PRINCIPLED else \
            candidate.inputs.get("Strength") if candidate.type == "EMISSION" else None
        if strength is not None and (strength.is_linked or strength.default_value > 0):
            return True
    return False


def _unwire_node(tree: bpy.types.NodeTree, node: bpy.types.Node) -> None:
    shader = node.inputs["Shader"]
    original = shader.links[0].from_socket if shader.is_linked else None
    targets = [link.to_socket for link in node.outputs["Shader"].links]
    tree.nodes.remove(node)
    for socket in targets:
        if original is not None:
            tree.links.new(original, socket)


def unwire_material(material: bpy.types.Material) -> None:
    """Take out the Group node (the original shading goes back to the output), the Material Output
    the bake added and `use_nodes` as it was."""
    tree = material.node_tree
    if tree is not None:
        for node in our_nodes(tree):
            _unwire_node(tree, node)
        specular.remove(tree)
    value = material.get(names.TAG)
    record = value.to_dict() if hasattr(value, "to_dict") else {}
    if tree is not None and record.get("output"):
        added = tree.nodes.get(record["output"])
        if added is not None and added.type == "OUTPUT_MATERIAL" and not added.inputs["Surface"].is_linked:
            tree.nodes.remove(added)
    if "emission_sampling" in record:
        material.cycles.emission_sampling = record["emission_sampling"]
        if not record.get("cycles_group", True) and "cycles" in material.keys():
            del material["cycles"]
    if record.get("use_nodes") is False:
        material.use_nodes = False
    if names.TAG in material:
        del material[names.TAG]
