"""The baked material replaces only the diffuse lighting (operators/specular.py): specular, metal,
transmission, coat and sheen keep their own response to the lamps and the world, through the views
and Clear."""
from __future__ import annotations

import math

import bpy  # first: bmesh exists only once bpy is imported
import bmesh
import pytest

from bench.render_compare import compare_renders, luminance, render
from lightmap_probe import our_nodes
from scripts.demo_scene import build_furniture_scene, clear_scene, principled_material, quad_object
from test_bake_operator import snapshot
from test_lamps_textures_world import add_lamp, diffuse_material, set_world

TAG = "radiosity_baker"


def copies(material: bpy.types.Material) -> list[bpy.types.Node]:
    return [n for n in material.node_tree.nodes if n.get(TAG) == "specular"]


def principled_copies(material: bpy.types.Material) -> list[bpy.types.Node]:
    return [n for n in copies(material) if n.bl_idname == "ShaderNodeBsdfPrincipled"]


def bake_default() -> None:
    bpy.context.view_layer.update()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}


def sphere(name: str, material: bpy.types.Material, location=(0.0, 0.0, 0.0), radius: float = 1.0) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=48, v_segments=24, radius=radius)
    bm.to_mesh(mesh)
    bm.free()
    mesh.shade_smooth()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def camera(location, target, lens: float = 50.0) -> None:
    from mathutils import Vector

    obj = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    obj.location = location
    obj.rotation_euler = (Vector(target) - Vector(location)).to_track_quat("-Z", "Y").to_euler()
    obj.data.lens = lens
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.scene.camera = obj


def test_each_principled_gets_the_copies_its_lobes_need():
    """A plastic gets one copy (black base: its specular layer); a plain metal one (its base as F0); a
    metal whose metallic is a texture, with some transmission, three (metal, glass, opaque), mixed by
    the same feeds; a Diffuse BSDF none. Each copy keeps the original's feeds (the texture) but for
    Metallic, Transmission, Emission Strength and Alpha."""
    clear_scene()
    set_world((0.2, 0.2, 0.2))
    add_lamp("SUN", (0, 0, 3), energy=2.0)
    plastic = principled_material("Plastic", (0.2, 0.5, 0.8))
    metal = principled_material("Metal", (0.9, 0.6, 0.3))
    metal.node_tree.nodes["Principled BSDF"].inputs["Metallic"].default_value = 1.0
    mixed = principled_material("Mixed", (0.7, 0.7, 0.7))
    tree = mixed.node_tree
    bsdf = tree.nodes["Principled BSDF"]
    texture = tree.nodes.new("ShaderNodeTexNoise")
    tree.links.new(texture.outputs["Fac"], bsdf.inputs["Metallic"])
    tree.links.new(texture.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Transmission Weight"].default_value = 0.3
    bsdf.inputs["Emission Strength"].default_value = 2.0
    matte = diffuse_material("Matte")
    for i, material in enumerate((plastic, metal, mixed, matte)):
        quad_object(material.name, [(2 * i, 0, 0), (2 * i + 1, 0, 0), (2 * i + 1, 1, 0), (2 * i, 1, 0)], material)
    quad_object("Ceiling", [(-1, -1, 2), (-1, 2, 2), (8, 2, 2), (8, -1, 2)], diffuse_material("Ceiling"))
    bake_default()

    (plastic_copy,) = principled_copies(plastic)
    assert tuple(plastic_copy.inputs["Base Color"].default_value)[:3] == (0, 0, 0) and plastic_copy.inputs["Metallic"].default_value == 0
    (metal_copy,) = principled_copies(metal)
    assert tuple(metal_copy.inputs["Base Color"].default_value)[:3] == pytest.approx((0.9, 0.6, 0.3))
    assert metal_copy.inputs["Metallic"].default_value == 1.0
    found = principled_copies(mixed)
    assert len(found) == 3
    by_kind = {(c.inputs["Metallic"].default_value, c.inputs["Transmission Weight"].default_value): c for c in found}
    assert set(by_kind) == {(1.0, 0.0), (0.0, 1.0), (0.0, 0.0)}
    for kind, copy in by_kind.items():
        fed = copy.inputs["Base Color"].links[0].from_socket if copy.inputs["Base Color"].is_linked else None
        assert (fed is None) == (kind == (0.0, 0.0))  # only the opaque copy's base is black
        if fed is not None:
            assert fed == texture.outputs["Color"]
        assert copy.inputs["Emission Strength"].default_value == 0.0 and copy.inputs["Alpha"].default_value == 1.0
        assert not copy.inputs["Metallic"].is_linked
    mixes = [n for n in copies(mixed) if n.bl_idname == "ShaderNodeMixShader"]
    linked = [m.inputs[0].links[0].from_socket for m in mixes if m.inputs[0].is_linked]
    values = [m.inputs[0].default_value for m in mixes if not m.inputs[0].is_linked]
    assert linked == [texture.outputs["Fac"]] and values == [pytest.approx(0.3)]
    assert not copies(matte)
    for material in (plastic, metal, mixed):
        assert our_nodes(material)[0].inputs["Specular"].is_linked
    assert not our_nodes(matte)[0].inputs["Specular"].is_linked


def test_shading_in_a_node_group_is_named_in_the_report():
    clear_scene()
    set_world((0.2, 0.2, 0.2))
    group = bpy.data.node_groups.new("Shiny Group", "ShaderNodeTree")
    group.interface.new_socket("Shader", in_out="OUTPUT", socket_type="NodeSocketShader")
    inner = group.nodes.new("ShaderNodeBsdfPrincipled")
    group.links.new(inner.outputs[0], group.nodes.new("NodeGroupOutput").inputs[0])
    material = principled_material("Grouped", (0.5, 0.5, 0.5))
    holder = material.node_tree.nodes.new("ShaderNodeGroup")
    holder.node_tree = group
    output = material.node_tree.get_output_node("CYCLES")
    material.node_tree.links.new(holder.outputs[0], output.inputs["Surface"])
    quad_object("Floor", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], material)
    add_lamp("SUN", (0, 0, 3), energy=2.0)
    bake_default()
    assert not copies(material)
    assert "material 'Grouped': shading inside a node group keeps no specular response" in bpy.context.scene.radiosity.last_skipped


def test_a_metal_looks_as_before_the_bake_in_every_view_and_after_clear(tmp_path):
    """A smooth copper sphere under a sun and a blue sky, nothing else in view: metal reflects only
    the lamps and the world, so after the bake its Baked view shades exactly as the original did
    (the metal copy is the user's own BSDF; the lightmap adds its zero diffuse light). The figures
    against Cycles are then the two renders' noise alone: measured^2 = noise_R^2 + noise_o^2 (the
    squared RMSEs add, bench/render_compare.py), within 25% for the noise estimates' own error on
    a few thousand pixels, and the mean within three of those RMSEs over sqrt(pixels). The same
    holds in the Original view; the Diffuse view shows the flat (black) albedo instead, and Clear
    gives the file back as it was. (Measured: the two renders are the same to the bit.)"""
    clear_scene()
    set_world((0.25, 0.35, 0.6))
    copper = principled_material("Copper", (0.95, 0.64, 0.54))
    bsdf = copper.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Metallic"].default_value = 1.0
    bsdf.inputs["Roughness"].default_value = 0.3
    sphere("Ball", copper)
    add_lamp("SUN", (0, 0, 3), rotation=(math.radians(40), 0, math.radians(30)), energy=3.0, angle=math.radians(5))
    camera((0, -6, 0.5), (0, 0, 0), lens=90)
    sampling = copper.cycles.emission_sampling  # (before 5.0 this stores Cycles' settings in the material)
    before = snapshot()
    bake_default()
    assert copper.cycles.emission_sampling == "NONE"  # the lightmap's Emission is no light to sample
    scene = bpy.context.scene
    result = compare_renders(scene, 32, ours_samples=32, size=(80, 80), whole_materials=True).figures
    print("copper sphere, Baked view, whole materials:", result)
    bound = math.hypot(result["noise"]["rmse"], result["ours_noise"]["rmse"])
    assert result["pixels"] > 2000
    assert result["rmse"] <= 1.25 * bound
    assert abs(result["mean_ratio"] - 1) <= 3 * bound / math.sqrt(result["pixels"]) + 1e-3

    scene.radiosity.view = "DIFFUSE"
    flat = render(scene, 4, 0, (80, 80))
    covered = flat[..., 3] > 0.999
    assert luminance(flat)[covered].max() < 1e-6  # a metal's diffuse albedo is 0
    scene.radiosity.view = "BAKED"
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert snapshot() == before and copper.cycles.emission_sampling == sampling


def test_furniture_with_a_metal_table_keeps_its_mean_with_whole_materials():
    """The furniture blockout with a brushed-steel table and a coated chair, baked at the default
    preset and rendered with whole materials (the bake's materials against the scene as shaded): the
    image's mean is within 15% of Cycles' (the bound for a metal asset), beyond the mean's noise in
    both renders (their seeds' mean ratios). The steel is not black: over its pixels (those black in
    the diffuse-only reference, a metal's diffuse albedo being 0), ours is within 15% of Cycles too.
    What stays apart is light the lightmap never holds: the sun reflected by the steel onto the wall
    (a caustic, Cycles' fireflies there) and the specular layer's dimming of the diffuse under it."""
    build_furniture_scene()
    steel = bpy.data.materials["Table Wood"]
    bsdf = steel.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.75, 0.75, 0.78, 1.0)
    bsdf.inputs["Metallic"].default_value = 1.0
    bsdf.inputs["Roughness"].default_value = 0.35
    chair = bpy.data.materials["Chair Paint"].node_tree.nodes["Principled BSDF"]
    chair.inputs["Roughness"].default_value = 0.2
    chair.inputs["Coat Weight"].default_value = 0.5
    bake_default()
    scene = bpy.context.scene
    size = (160, 100)
    whole = compare_renders(scene, 32, ours_samples=16, size=size, whole_materials=True)
    diffuse = compare_renders(scene, 16, ours_samples=4, size=size)
    f = whole.figures
    print("metal-table furniture, whole materials:", {k: f[k] for k in ("rmse", "mean_ratio", "off_share")},
          "noise", f["noise"]["mean_ratio"], f["ours_noise"]["mean_ratio"])
    noise = abs(f["noise"]["mean_ratio"] - 1) + abs(f["ours_noise"]["mean_ratio"] - 1)
    assert abs(f["mean_ratio"] - 1) <= 0.15 + noise
    black = luminance(diffuse.reference)
    steel_pixels = whole.mask & diffuse.mask & (black < 0.02 * black[diffuse.mask].mean())
    assert steel_pixels.sum() > 300  # the table top and legs
    ratio = luminance(whole.ours)[steel_pixels].mean() / luminance(whole.reference)[steel_pixels].mean()
    print("the steel:", int(steel_pixels.sum()), "pixels, ours / Cycles", ratio)
    assert abs(ratio - 1) <= 0.15 + noise


def test_a_group_from_an_earlier_version_is_replaced_in_place():
    """A file baked before the group had its Specular input: a re-bake puts the new group in every
    material, keeps each link by its socket's name and the view, and leaves one group."""
    clear_scene()
    set_world((0.2, 0.2, 0.2))
    add_lamp("SUN", (0, 0, 3), energy=2.0)
    plastic = principled_material("Plastic", (0.2, 0.5, 0.8))
    quad_object("Floor", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], plastic)
    bake_default()
    node = our_nodes(plastic)[0]
    old = node.node_tree
    for link in list(node.inputs["Specular"].links):
        plastic.node_tree.links.remove(link)
    old.interface.remove(next(i for i in old.interface.items_tree if i.name == "Specular"))
    bpy.context.scene.radiosity.view = "ORIGINAL"
    bake_default()
    groups = [g for g in bpy.data.node_groups if g.get(TAG) == "shader"]
    assert len(groups) == 1 and "Specular" in groups[0].interface.items_tree and groups[0].name == "Radiosity Bake"
    node = our_nodes(plastic)[0]
    assert node.node_tree == groups[0] and node.inputs["Specular"].is_linked
    assert node.inputs["Shader"].links[0].from_node.name == "Principled BSDF"
    assert plastic.node_tree.get_output_node("CYCLES").inputs["Surface"].links[0].from_node == node
    assert groups[0].nodes["Show Bake"].outputs[0].default_value == 1.0  # a new bake shows itself
