"""Materials and shading normals as Cycles renders them, read from the scene, and the material wiring
that multiplies a stored irradiance by the material's own colour (checked in the node graph and by a
Cycles render of a textured floor against a plain render of it)."""
from __future__ import annotations

import math
import sys

import bpy  # first: bmesh exists only once bpy is imported
import bmesh
import numpy as np
import pytest
from mathutils import Matrix

from lightmap_probe import atlas, our_nodes, pixels
from scripts.demo_scene import clear_scene, mesh_object, principled_material, quad_object
from test_lamps_textures_world import add_lamp, diffuse_material, set_uv, set_world, textured_material
from test_scene_kinds import bake


def read():
    return sys.modules["bl_ext.radiosity_test.radiosity_baker.operators.scene_io"].read_scene(bpy.context)


def surfaces(scene_read) -> dict:
    return {s.name: s for s in scene_read.scene.surfaces}


def test_principled_albedo_default_grey_and_emission_in_a_group():
    clear_scene()
    set_world()
    add_lamp("SUN", (0, 0, 3), energy=1.0)
    metal = principled_material("Half Metal", (0.8, 0.4, 0.2))
    bsdf = metal.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Metallic"].default_value = 0.5
    bsdf.inputs["Transmission Weight"].default_value = 0.2
    quad_object("Metal", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], metal)

    # an Emission shader inside a node group, reached through a reroute and the group's socket
    group = bpy.data.node_groups.new("Glow Group", "ShaderNodeTree")
    group.interface.new_socket("Shader", in_out="OUTPUT", socket_type="NodeSocketShader")
    strength = group.interface.new_socket("Strength", in_out="INPUT", socket_type="NodeSocketFloat")
    strength.default_value = 1.0
    inner_in, inner_out = group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")
    emit = group.nodes.new("ShaderNodeEmission")
    emit.inputs["Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    group.links.new(inner_in.outputs["Strength"], emit.inputs["Strength"])
    group.links.new(emit.outputs[0], inner_out.inputs[0])
    glow = bpy.data.materials.new("Grouped Glow")
    if glow.node_tree is None:  # before 5.0
        glow.use_nodes = True
    tree = glow.node_tree
    for node in list(tree.nodes):
        tree.nodes.remove(node)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    holder = tree.nodes.new("ShaderNodeGroup")
    holder.node_tree = group
    holder.inputs["Strength"].default_value = 3.0
    reroute = tree.nodes.new("NodeReroute")
    tree.links.new(holder.outputs[0], reroute.inputs[0])
    tree.links.new(reroute.outputs[0], out.inputs["Surface"])
    quad_object("Glow", [(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)], glow)

    # a face with an empty slot, and a normal map
    bumpy = principled_material("Bumpy", (0.5, 0.5, 0.5))
    normal_map = bumpy.node_tree.nodes.new("ShaderNodeNormalMap")
    bumpy.node_tree.links.new(normal_map.outputs[0], bumpy.node_tree.nodes["Principled BSDF"].inputs["Normal"])
    two = mesh_object("Two Slots", [(2, 0, 0), (3, 0, 0), (3, 1, 0), (2, 1, 0), (4, 0, 0), (4, 1, 0)],
                      [(0, 1, 2, 3), (1, 4, 5, 2)], bumpy)
    two.data.materials.append(None)
    two.data.polygons[1].material_index = 1
    scene_read = read()
    found = surfaces(scene_read)
    np.testing.assert_allclose(found["Metal"].reflectance[0], np.array([0.8, 0.4, 0.2]) * 0.5 * 0.8, rtol=1e-6)
    np.testing.assert_allclose(found["Glow"].emission[0], np.array([1.0, 0.5, 0.25]) * 3.0 * math.pi, rtol=1e-6)
    np.testing.assert_allclose(found["Two Slots"].reflectance, [[0.5] * 3, [0.8] * 3], rtol=1e-6)
    notes = "\n".join(scene_read.notes)
    assert "specular, metal, sheen and coat bounce no light" in notes
    assert "'Bumpy': normal and bump maps are not simulated" in notes
    assert "'Two Slots': empty material slot" in notes


def test_shading_normals_are_read_as_cycles_shades():
    """Smooth shading gives interpolated normals (a UV sphere's are radial); custom split normals are
    read as set; both go to world space through the inverse transpose of a non-uniform matrix."""
    clear_scene()
    set_world()
    add_lamp("SUN", (0, 0, 3), energy=1.0)
    white = diffuse_material("White")
    mesh = bpy.data.meshes.new("Ball")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=8, radius=1.0)
    bm.to_mesh(mesh)
    bm.free()
    mesh.shade_smooth()
    mesh.materials.append(white)
    ball = bpy.data.objects.new("Ball", mesh)
    bpy.context.scene.collection.objects.link(ball)
    ball.matrix_world = Matrix.Translation((5, 0, 0)) @ Matrix.Rotation(0.5, 4, "Z") @ Matrix.Diagonal((1, 2, 0.5, 1))
    tile = quad_object("Tile", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], white)
    tilted = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    tile.data.normals_split_custom_set([tuple(tilted)] * 4)
    tile.rotation_euler = (0, 0, math.radians(90))
    scene_read = read()
    found = surfaces(scene_read)
    # the ball: world normal = inverse transpose x local radial direction
    matrix = np.array(ball.matrix_world)
    local = np.linalg.solve(matrix[:3, :3], (found["Ball"].positions - matrix[:3, 3]).T).T
    corners = found["Ball"].patch_corners
    used = corners >= 0
    expected = local[corners[used]] @ np.linalg.inv(matrix[:3, :3])
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    # Blender averages face normals at a vertex (not exactly radial near the poles): within 0.02,
    # where face normals are up to 0.2 off on this 16 x 8 sphere
    error = np.linalg.norm(found["Ball"].corner_normals[used] - expected, axis=1)
    assert error.max() < 0.02, error.max()
    p = found["Ball"].positions[np.maximum(corners, 0)]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    face /= np.linalg.norm(face, axis=1, keepdims=True)
    assert np.linalg.norm(face[:, None, :].repeat(4, 1)[used] - expected, axis=1).max() > 0.15
    # the tile: the custom normal turned 90 degrees about z
    np.testing.assert_allclose(found["Tile"].corner_normals[0, :4], [[0.0, tilted[0], tilted[2]]] * 4, atol=1e-4)  # stored compressed


def test_a_material_without_nodes_before_5_is_read_by_its_display_colour():
    if bpy.app.version >= (5, 0, 0):
        pytest.skip("5.0 always renders materials with their nodes")
    clear_scene()
    set_world()
    add_lamp("SUN", (0, 0, 3), energy=1.0)
    plain = bpy.data.materials.new("No Nodes")
    plain.diffuse_color = (0.2, 0.3, 0.4, 1)
    quad_object("Plain", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], plain)
    np.testing.assert_allclose(surfaces(read())["Plain"].reflectance[0], (0.2, 0.3, 0.4), rtol=1e-6)


# --- storing irradiance ----------------------------------------------------------------------------

SUN = 3.0  # W/m^2 on the floor, the sun straight above


def textured_floor() -> bpy.types.Object:
    """A floor with a 64 x 64 checker texture much finer than the lightmap's texels, under a sun."""
    clear_scene()
    set_world()
    size = 64
    image = bpy.data.images.new("Checker", size, size, alpha=False, float_buffer=True)
    y, x = np.mgrid[0:size, 0:size]
    values = np.where((x // 4 + y // 4) % 2 == 0, 0.9, 0.1)
    pixels = np.ones((size, size, 4))
    pixels[..., 0], pixels[..., 1], pixels[..., 2] = values, 0.5 * values, 0.25 + 0.5 * values
    image.pixels.foreach_set(pixels.astype(np.float32).ravel())
    image.pack()
    material = textured_material("Checker Floor", image, principled=False)
    floor = quad_object("Floor", [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], material)
    set_uv(floor, "UVMap", [(0, 0), (1, 0), (1, 1), (0, 1)])
    add_lamp("SUN", (0, 0, 3), energy=SUN)
    return floor


def render(path: str) -> np.ndarray:
    scene = bpy.context.scene
    camera = bpy.data.objects.get("Camera") or bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    if camera.name not in scene.objects:
        scene.collection.objects.link(camera)
    camera.data.type, camera.data.ortho_scale = "ORTHO", 1.6
    camera.location, camera.rotation_euler = (0, 0, 2), (0, 0, 0)
    scene.camera = camera
    scene.render.engine = "CYCLES"
    scene.cycles.device, scene.cycles.samples, scene.cycles.use_denoising = "CPU", 16, False
    scene.cycles.seed = 0
    scene.render.resolution_x = scene.render.resolution_y = 128
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(path)
    values = np.array(image.pixels[:], dtype=np.float64).reshape(128, 128, -1)[..., :3]
    bpy.data.images.remove(image)
    return values


def test_irradiance_store_wires_the_material_colour_and_renders_the_texture_sharp(tmp_path):
    """With store irradiance the material's own Base Color feed (the image) multiplies the lightmap:
    the node graph says so, the texels hold the floor's irradiance / pi (sun S straight above: E = S,
    within 1%), and a Cycles render of the baked view matches a plain render of the lit floor at the
    texture's full resolution. With store radiosity the texels hold colour too and the render loses
    the texture's detail finer than a texel."""
    textured_floor()
    plain = render(str(tmp_path / "plain.exr"))
    inside = np.s_[8:-8, 8:-8]  # the floor fills the frame; keep off its edges
    contrast = plain[inside][..., 0].max() / plain[inside][..., 0].min()
    assert contrast > 5  # the checker: 0.9 against 0.1

    bake("irradiance", spacing=0.25)
    node = our_nodes(bpy.data.materials["Checker Floor"])[0]
    texture = next(n for n in bpy.data.materials["Checker Floor"].node_tree.nodes if n.type == "TEX_IMAGE")
    assert node.inputs["Albedo"].links[0].from_socket == texture.outputs["Color"]
    assert node.node_tree.nodes["Store Irradiance"].outputs[0].default_value == 1.0
    texels = pixels(atlas())
    np.testing.assert_allclose(texels[texels[..., 3] > 0][:, :3], SUN / math.pi, rtol=0.01)
    bpy.context.scene.radiosity.view = "BAKED"
    baked = render(str(tmp_path / "baked.exr"))
    error = np.abs(baked[inside] - plain[inside]).mean() / plain[inside].mean()
    print("irradiance store vs plain render: mean abs difference", error)
    assert error < 0.03

    bake("radiosity", spacing=0.25)
    assert our_nodes(bpy.data.materials["Checker Floor"])[0].node_tree.nodes["Store Irradiance"].outputs[0].default_value == 0.0
    blurred = render(str(tmp_path / "radiosity.exr"))
    assert blurred[inside][..., 0].max() / blurred[inside][..., 0].min() < 0.5 * contrast
