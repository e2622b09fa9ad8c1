"""Blender lamps, textured materials and the world, read by the extension and baked.

Lamps: for each lamp type, a single white Diffuse plane is baked by the extension, then by Cycles
(`bpy.ops.object.bake(type='DIFFUSE', pass_filter={'DIRECT', 'COLOR'})`) through the same lightmap UV
layer into an image of the same size, so the two compare texel by texel. A lone plane receives
only direct light, so both are reflectance x irradiance / pi.
"""
from __future__ import annotations

import math
import sys

import bpy  # first: bmesh exists only once bpy is imported
import bmesh
import numpy as np
import pytest

from lightmap_probe import attribute_name, object_texels, shown_coordinates
from scripts.demo_scene import clear_scene, mesh_object, principled_material, quad_object
from test_bake_operator import IMAGE, bake

SENTINEL = -1.0
REFLECTANCE = 0.8
CYCLES_SAMPLES = 64


def scene_io():
    return sys.modules["bl_ext.radiosity_test.radiosity_baker.operators.scene_io"]


def node_tree(owner: bpy.types.Material | bpy.types.World) -> bpy.types.NodeTree:
    """A material's or world's node tree: before Blender 5.0 a new one has none until use_nodes."""
    if owner.node_tree is None:
        owner.use_nodes = True
    return owner.node_tree


def diffuse_material(name: str, colour=(REFLECTANCE,) * 3) -> bpy.types.Material:
    """A Lambertian Diffuse BSDF (Principled's specular layer would dim Cycles' diffuse pass)."""
    material = bpy.data.materials.new(name)
    tree = node_tree(material)
    for node in list(tree.nodes):
        tree.nodes.remove(node)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (*colour, 1.0)
    diffuse.inputs["Roughness"].default_value = 0.0
    tree.links.new(diffuse.outputs["BSDF"], out.inputs["Surface"])
    material.diffuse_color = (*colour, 1.0)
    return material


def set_world(colour=(0.0, 0.0, 0.0), strength: float = 1.0) -> None:
    world = bpy.context.scene.world or bpy.data.worlds.new("World")
    bpy.context.scene.world = world
    background = node_tree(world).nodes["Background"]
    background.inputs["Color"].default_value = (*colour, 1.0)
    background.inputs["Strength"].default_value = strength


NEWER_THAN_4_2 = {"exposure", "normalize"}  # light settings Blender 4.2 does not have


def add_lamp(kind: str, location, rotation=(0.0, 0.0, 0.0), **settings) -> bpy.types.Object:
    """A lamp with `settings`; on Blender 4.2 those it lacks are left out (its lamps behave as with
    exposure 0 and Normalize on), for both our bake and Cycles'."""
    light = bpy.data.lights.new(f"{kind.title()} Light", kind)
    for name, value in settings.items():
        if name in NEWER_THAN_4_2 and not hasattr(light, name):
            continue
        setattr(light, name, value)
    obj = bpy.data.objects.new(f"{kind.title()} Lamp", light)
    obj.location = location
    obj.rotation_euler = rotation
    bpy.context.scene.collection.objects.link(obj)
    return obj


def image_pixels(image: bpy.types.Image) -> np.ndarray:
    width, height = image.size
    pixels = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(height, width, 4).astype(np.float64)


def cycles_direct(obj: bpy.types.Object, samples: int = CYCLES_SAMPLES, seed: int = 0) -> np.ndarray:
    """(h, w, 3) Cycles' diffuse direct light of `obj` through our lightmap UVs (SENTINEL where not baked)."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device, cy.samples, cy.seed = "CPU", samples, seed
    cy.use_denoising = False
    cy.use_adaptive_sampling = False
    cy.sample_clamp_direct = cy.sample_clamp_indirect = 0.0
    scene.radiosity.view = "ORIGINAL"  # our switch back to each material's own shading
    width, height = bpy.data.images[IMAGE].size
    image = bpy.data.images.get("Cycles Direct") or bpy.data.images.new("Cycles Direct", width, height, float_buffer=True)
    image.pixels.foreach_set(np.full(width * height * 4, SENTINEL, dtype=np.float32))
    for slot in obj.material_slots:
        tree = slot.material.node_tree
        node = tree.nodes.get("Cycles Target") or tree.nodes.new("ShaderNodeTexImage")
        node.name = "Cycles Target"
        node.image = image
        tree.nodes.active = node
    layer = obj.data.uv_layers.get("Cycles Lightmap") or obj.data.uv_layers.new(name="Cycles Lightmap")
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data  # a plain mesh: same corners
    values = np.empty(len(evaluated.loops) * 3, dtype=np.float32)
    evaluated.attributes[attribute_name()].data.foreach_get("vector", values)
    uv, shown = shown_coordinates(values.reshape(-1, 3), len(evaluated.loops), obj, None)
    assert shown.all()
    layer.data.foreach_set("uv", uv.astype(np.float32).ravel())
    obj.data.uv_layers.active = layer
    layer.active_render = True
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "COLOR"}, margin=0, use_clear=False) == {"FINISHED"}
    return image_pixels(image)[..., :3]


def _from_neighbours(values: np.ndarray) -> np.ndarray:
    """Fill texels without an estimate (chart borders: a neighbour is missing) with the largest
    estimate among their 8 neighbours; 0 where none has one."""
    padded = np.pad(values, ((1, 1), (1, 1), (0, 0)), constant_values=np.nan)
    height, width = values.shape[:2]
    stack = np.stack([padded[1 + dy:1 + dy + height, 1 + dx:1 + dx + width]
                      for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    with np.errstate(all="ignore"):
        fill = np.nan_to_num(np.nanmax(np.where(np.isnan(stack), -np.inf, stack), axis=0), nan=0.0, neginf=0.0)
    return np.where(np.isnan(values), fill, values)


def compare(obj: bpy.types.Object, samples: int = CYCLES_SAMPLES) -> dict:
    """Ours against Cycles on the texels both baked.

    Per-texel tolerance, from the two things that may separate a correct bake from the reference:
    - Cycles' noise: two seeds give sigma = RMS(A - B) / sqrt(2) per bake, sigma / sqrt(2) for their
      mean (the reference); 4 of those.
    - our interpolation: VPLs sit on texel corners (spacing = texel size here), a texel is the bilinear
      blend of its VPLs, which misses the field's curvature by h^2/8 Laplacian(E) at the texel centre;
      the reference's own discrete Laplacian (h^2 Laplacian) / 8 estimates it, taken twice.
    - where a VPL stands in its texel: at the footprint's centroid, while Cycles averages jittered
      points over the part of the texel inside the face (border texels), and a soft lamp's fixed
      sample set moves its effective centre by a fraction of its radius: a quarter texel times the
      reference's gradient.
    - plus 0.5% of the mean for float rounding and the lamp-radius bias of either side.
    """
    ours = image_pixels(bpy.data.images[IMAGE])
    first = cycles_direct(obj, samples, seed=0)
    second = cycles_direct(obj, samples, seed=1)
    both = (ours[..., 3] > 0) & (first[..., 0] != SENTINEL) & (second[..., 0] != SENTINEL)
    reference_image = np.where(both[..., None], 0.5 * (first + second), np.nan)
    laplacian = np.full(reference_image.shape, np.nan)
    r = reference_image
    laplacian[1:-1, 1:-1] = r[2:, 1:-1] + r[:-2, 1:-1] + r[1:-1, 2:] + r[1:-1, :-2] - 4 * r[1:-1, 1:-1]
    gradient = np.full(reference_image.shape, np.nan)
    gradient[1:-1, 1:-1] = 0.5 * np.hypot(r[2:, 1:-1] - r[:-2, 1:-1], r[1:-1, 2:] - r[1:-1, :-2])
    laplacian, gradient = _from_neighbours(np.abs(laplacian))[both], _from_neighbours(gradient)[both]
    ours, reference = ours[..., :3][both], reference_image[both]
    sigma = float(np.sqrt(np.mean((first[both] - second[both]) ** 2) / 2))
    scale = float(reference.mean())
    tolerance = 4 * sigma / np.sqrt(2) + 2 * laplacian / 8 + gradient / 4 + 0.005 * scale
    error = np.abs(ours - reference)
    return {
        "texels": int(both.sum()),
        "mean_error": float(ours.mean() / scale - 1.0),
        "rel_rmse": float(np.sqrt(np.mean(error ** 2)) / scale),
        "rel_noise": sigma / np.sqrt(2) / scale,
        "within": float(np.mean(error <= tolerance)),
        "worst_over_tolerance": float((error / tolerance).max()),
        "reference_mean": scale,
    }


FLOOR = [(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)]
LAMPS = {
    "point": ("POINT", (0.3, -0.2, 1.5), (0, 0, 0), dict(energy=200.0, shadow_soft_size=0.05)),
    "point-radius": ("POINT", (0.3, -0.2, 1.0), (0, 0, 0), dict(energy=200.0, shadow_soft_size=0.3)),  # soft falloff
    "point-sphere": ("POINT", (0.3, -0.2, 1.0), (0, 0, 0), dict(energy=200.0, shadow_soft_size=0.3,
                                                                use_soft_falloff=False)),
    "spot": ("SPOT", (0.0, -0.5, 1.5), (math.radians(20), 0, 0),
             dict(energy=300.0, shadow_soft_size=0.05, spot_size=math.radians(70), spot_blend=0.4)),
    "sun": ("SUN", (0.0, 0.0, 3.0), (math.radians(35), 0, math.radians(20)), dict(energy=2.0)),
    "area-square": ("AREA", (0.0, 0.0, 1.2), (0, 0, 0), dict(energy=150.0, shape="SQUARE", size=1.0)),
    "area-rectangle": ("AREA", (0.2, 0.0, 1.0), (math.radians(15), 0, math.radians(30)),
                       dict(energy=150.0, shape="RECTANGLE", size=1.5, size_y=0.5)),
    "area-disk": ("AREA", (0.0, 0.3, 1.0), (0, 0, 0), dict(energy=150.0, shape="DISK", size=1.2)),
    "area-ellipse": ("AREA", (0.0, 0.0, 1.0), (0, 0, math.radians(45)),
                     dict(energy=150.0, shape="ELLIPSE", size=1.6, size_y=0.6, normalize=False)),
}


SHADOWED = {  # a black plate (reflectance 0: it blocks, reflects nothing) between lamp and floor
    "point-shadow": ("POINT", (0.0, 0.0, 1.5), (0, 0, 0), dict(energy=200.0, shadow_soft_size=0.0)),
    "area-shadow": ("AREA", (0.0, 0.0, 1.5), (0, 0, 0), dict(energy=200.0, shape="SQUARE", size=0.6)),
    "soft-point-shadow": ("POINT", (0.0, 0.0, 1.5), (0, 0, 0), dict(energy=200.0, shadow_soft_size=0.25)),
}


@pytest.mark.parametrize("lamp", list(LAMPS) + list(SHADOWED))
def test_lamp_direct_light_matches_cycles(lamp):
    clear_scene()
    set_world()
    floor = quad_object("Floor", FLOOR, diffuse_material("White"))
    kind, location, rotation, settings = {**LAMPS, **SHADOWED}[lamp]
    add_lamp(kind, location, rotation, **settings)
    if lamp in SHADOWED:
        quad_object("Plate", [(-0.4, -0.3, 0.7), (0.3, -0.3, 0.7), (0.3, 0.4, 0.7), (-0.4, 0.4, 0.7)],
                    diffuse_material("Black", (0.0, 0.0, 0.0)))
    assert bake(spacing=0.1) == {"FINISHED"}
    result = compare(floor)
    print(lamp, result)
    assert result["texels"] > 500
    assert abs(result["mean_error"]) < 0.03, result
    assert result["within"] >= 0.99, result  # texel by texel (see compare), 1% slack for chart borders
    assert result["rel_rmse"] < 0.05, result


def test_hidden_and_disabled_lamps_do_not_shoot():
    clear_scene()
    set_world()
    quad_object("Floor", FLOOR, diffuse_material("White"))
    add_lamp("POINT", (0, 0, 1), energy=100.0)
    hidden = add_lamp("POINT", (1, 0, 1), energy=100.0)
    hidden.name = "Hidden Lamp"
    hidden.hide_set(True)
    disabled = add_lamp("SUN", (0, 0, 1), energy=3.0)
    disabled.name = "Disabled Sun"
    disabled.hide_render = True
    dark = add_lamp("SPOT", (0, 0, 1), energy=0.0)
    dark.name = "Dark Spot"
    read = scene_io().read_scene(bpy.context)
    assert [lamp.name for lamp in read.scene.lamps] == ["Point Lamp"]
    notes = "\n".join(read.notes)
    for name in ("Hidden Lamp", "Disabled Sun", "Dark Spot"):
        assert f"lamp '{name}'" in notes, notes


def test_lamp_units_and_frames():
    """Light numbers to physical ones: exposure, Normalize off, object scale, directions, axes."""
    clear_scene()
    set_world()
    quad_object("Floor", FLOOR, diffuse_material("White"))
    area = add_lamp("AREA", (0, 0, 2), (0, 0, math.radians(90)), energy=10.0, shape="RECTANGLE", size=2.0,
                    size_y=0.5, normalize=False, exposure=1.0)
    area.scale = (1.5, 2.0, 1.0)
    add_lamp("SUN", (0, 0, 5), (math.radians(90), 0, 0), energy=4.0, angle=math.radians(2.0))
    read = scene_io().read_scene(bpy.context)
    lamps = {lamp.kind: lamp for lamp in read.scene.lamps}
    a, s = lamps["area"], lamps["sun"]
    assert a.size == pytest.approx((3.0, 1.0)) and a.shape == "rectangle"
    exposure = 2.0 if hasattr(area.data, "exposure") else 1.0  # 2^exposure
    per_area = 3.0 if hasattr(area.data, "normalize") else 1.0  # Normalize off: energy per m^2, times the area
    assert a.power == pytest.approx(10.0 * exposure * per_area)
    np.testing.assert_allclose(a.direction, [0, 0, -1], atol=1e-6)
    np.testing.assert_allclose(a.axis_u, [0, 1, 0], atol=1e-6)  # local X turned 90 degrees about Z
    assert s.power == pytest.approx(4.0) and s.radius == pytest.approx(math.radians(1.0))
    np.testing.assert_allclose(s.direction, [0, 1, 0], atol=1e-6)  # -Z tipped 90 degrees about X


# --- textures ---------------------------------------------------------------------------------


def halves_image(name: str, left, right, size: int = 32, byte_srgb: bool = False) -> bpy.types.Image:
    """An image whose left half (u < 0.5) is `left` and right half `right` (scene-linear colours;
    stored sRGB-encoded in an 8-bit sRGB image when byte_srgb)."""
    image = bpy.data.images.new(name, size, size, alpha=False, float_buffer=not byte_srgb)
    pixels = np.ones((size, size, 4))
    pixels[:, : size // 2, :3] = left
    pixels[:, size // 2:, :3] = right
    if byte_srgb:
        image.colorspace_settings.name = "sRGB"
        rgb = pixels[..., :3]
        pixels[..., :3] = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * rgb ** (1 / 2.4) - 0.055)
    image.pixels.foreach_set(pixels.astype(np.float32).ravel())
    image.pack()
    return image


def textured_material(name: str, image: bpy.types.Image, uv_map: str | None = None,
                      principled: bool = True) -> bpy.types.Material:
    material = principled_material(name, (0.5, 0.5, 0.5)) if principled else diffuse_material(name)
    tree = material.node_tree
    shader = tree.nodes.get("Principled BSDF") or next(n for n in tree.nodes if n.type == "BSDF_DIFFUSE")
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    tree.links.new(texture.outputs["Color"], shader.inputs["Base Color" if principled else "Color"])
    if uv_map is not None:
        uv = tree.nodes.new("ShaderNodeUVMap")
        uv.uv_map = uv_map
        tree.links.new(uv.outputs["UV"], texture.inputs["Vector"])
    return material


def set_uv(obj: bpy.types.Object, name: str, loop_uv) -> None:
    layer = obj.data.uv_layers.get(name) or obj.data.uv_layers.new(name=name)
    layer.data.foreach_set("uv", np.asarray(loop_uv, dtype=np.float32).ravel())


def test_textures_per_face_materials_and_colour_space_are_read():
    clear_scene()
    set_world()
    linear = halves_image("Linear Halves", (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    srgb = halves_image("sRGB Halves", (0.5, 0.2, 0.2), (0.2, 0.2, 0.5), byte_srgb=True)
    plain = principled_material("Plain Green", (0.1, 0.6, 0.1))
    # two faces, two slots: face 0 plain, face 1 textured through the second UV map
    obj = mesh_object("Two Faces", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0)],
                      [(0, 1, 2, 3), (1, 4, 5, 2)], plain)
    obj.data.materials.append(textured_material("Textured", srgb, uv_map="Paint"))
    obj.data.polygons[1].material_index = 1
    set_uv(obj, "UVMap", np.zeros((8, 2)))
    set_uv(obj, "Paint", [(0, 0), (1, 0), (1, 1), (0, 1)] * 2)
    other = quad_object("Floor", FLOOR, textured_material("Floor Texture", linear))  # active render UV
    set_uv(other, "UVMap", [(0, 0), (1, 0), (1, 1), (0, 1)])
    add_lamp("POINT", (0, 0, 1), energy=10.0)
    read = scene_io().read_scene(bpy.context)
    surfaces = {s.name: s for s in read.scene.surfaces}
    two = surfaces["Two Faces"]
    np.testing.assert_allclose(two.reflectance[0], (0.1, 0.6, 0.1), rtol=1e-6)
    np.testing.assert_allclose(two.reflectance[1], (1.0, 1.0, 1.0))
    assert list(two.reflectance_texture) == [-1, 0] and list(two.emission_texture) == [-1, -1]
    np.testing.assert_allclose(two.material_uv[1], [(0, 0), (1, 0), (1, 1), (0, 1)])
    # an 8-bit sRGB image comes back scene linear (to 8-bit rounding)
    texture = two.textures[0]
    np.testing.assert_allclose(texture[0, 0], (0.5, 0.2, 0.2), atol=0.004)
    np.testing.assert_allclose(texture[0, -1], (0.2, 0.2, 0.5), atol=0.004)
    floor = surfaces["Floor"]
    assert list(floor.reflectance_texture) == [0]
    np.testing.assert_allclose(floor.textures[0][5, 3], (1, 0, 0))


def test_textured_emission_and_unknown_graphs_fall_back():
    clear_scene()
    set_world()
    image = halves_image("Glow", (1.0, 1.0, 0.0), (0.0, 1.0, 1.0))
    glow = principled_material("Glow", (0.5, 0.5, 0.5))
    tree = glow.node_tree
    bsdf = tree.nodes["Principled BSDF"]
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    tree.links.new(texture.outputs["Color"], bsdf.inputs["Emission Color"])
    bsdf.inputs["Emission Strength"].default_value = 2.0
    odd = principled_material("Odd Graph", (0.3, 0.3, 0.3))
    odd.diffuse_color = (0.2, 0.4, 0.6, 1.0)
    noise = odd.node_tree.nodes.new("ShaderNodeTexNoise")
    odd.node_tree.links.new(noise.outputs["Color"], odd.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
    panel = quad_object("Panel", FLOOR, glow)
    set_uv(panel, "UVMap", [(0, 0), (1, 0), (1, 1), (0, 1)])
    quad_object("Odd", [(-2, -2, 1), (-2, 2, 1), (2, 2, 1), (2, -2, 1)], odd)
    read = scene_io().read_scene(bpy.context)
    surfaces = {s.name: s for s in read.scene.surfaces}
    np.testing.assert_allclose(surfaces["Panel"].emission[0], [2.0 * math.pi] * 3)
    assert list(surfaces["Panel"].emission_texture) == [0]
    np.testing.assert_allclose(surfaces["Odd"].reflectance[0], (0.2, 0.4, 0.6), rtol=1e-6)
    assert any("'Odd Graph'" in line for line in read.notes), read.notes


def test_textured_floor_colours_the_bounce_on_a_wall():
    """Floor half red (x < 0) half blue, lit by a sun from straight above; the wall standing on its
    back edge gets no direct light, only the floor's bounce: redder above the red half."""
    clear_scene()
    set_world()
    floor = quad_object("Floor", [(-1, 0, 0), (1, 0, 0), (1, 2, 0), (-1, 2, 0)],
                        textured_material("Red Blue", halves_image("Red Blue", (0.9, 0.05, 0.05), (0.05, 0.05, 0.9)),
                                          principled=False))
    set_uv(floor, "UVMap", [(0, 0), (1, 0), (1, 1), (0, 1)])
    white = diffuse_material("Wall White", (0.8, 0.8, 0.8))
    left = quad_object("Wall Left", [(-1, 0, 0), (-1, 0, 0.5), (0, 0, 0.5), (0, 0, 0)], white)  # faces +y
    right = quad_object("Wall Right", [(0, 0, 0), (0, 0, 0.5), (1, 0, 0.5), (1, 0, 0)], white)
    add_lamp("SUN", (0, 1, 3), energy=3.0)
    assert bake(spacing=0.1) == {"FINISHED"}

    def mean_rgb(obj):
        return object_texels(obj)[:, :3].mean(axis=0)

    red_side, blue_side = mean_rgb(left), mean_rgb(right)
    print("wall left", red_side, "wall right", blue_side)
    assert red_side[0] > 2.0 * red_side[2] > 0
    assert blue_side[2] > 2.0 * blue_side[0] > 0
    # the floor itself shows its texture: reflectance x sun / pi
    floor_rgb = mean_rgb(floor)
    np.testing.assert_allclose(floor_rgb[[0, 2]], [0.5 * (0.9 + 0.05) * 3.0 / math.pi] * 2, rtol=0.05)


# --- world ------------------------------------------------------------------------------------


def test_uniform_sky_lights_an_open_plane():
    """Open scene, sky radiance L: an unoccluded upward plane receives E = pi L, radiance rho L."""
    clear_scene()
    set_world((0.25, 0.5, 1.0), strength=2.0)  # L = (0.5, 1, 2)
    quad_object("Floor", FLOOR, diffuse_material("White"))
    read = scene_io().read_scene(bpy.context)
    np.testing.assert_allclose(read.scene.sky, (0.5, 1.0, 2.0))
    assert not read.scene.lamps
    assert bake(spacing=0.2) == {"FINISHED"}
    pixels = image_pixels(bpy.data.images[IMAGE])
    covered = pixels[..., 3] > 0
    mean = pixels[..., :3][covered].mean(axis=0)
    np.testing.assert_allclose(mean, REFLECTANCE * np.array([0.5, 1.0, 2.0]), rtol=0.01)
    assert "sky" in bpy.context.scene.radiosity.last_effects


def closed_room() -> bpy.types.Object:
    """A 2 m cube seen from inside (normals inward), reflectance 0.8."""
    mesh = bpy.data.meshes.new("Room")
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=2.0)
    bmesh.ops.reverse_faces(bm, faces=bm.faces)  # normals inward
    bm.to_mesh(mesh)
    bm.free()
    room = bpy.data.objects.new("Room", mesh)
    mesh.materials.append(diffuse_material("Walls"))
    bpy.context.scene.collection.objects.link(room)
    return room


def test_sky_does_not_enter_a_closed_room():
    clear_scene()
    set_world((1.0, 1.0, 1.0), strength=5.0)
    closed_room()
    assert bake(spacing=0.25) == {"FINISHED"}
    pixels = image_pixels(bpy.data.images[IMAGE])
    assert pixels[..., :3][pixels[..., 3] > 0].max() < 1e-6


def test_lamps_outside_a_closed_room_do_not_light_it():
    clear_scene()
    set_world()
    closed_room()
    add_lamp("POINT", (0.0, 0.0, 3.0), energy=1000.0)
    add_lamp("SUN", (0.0, 0.0, 5.0), (math.radians(30), 0, 0), energy=5.0)
    assert bake(spacing=0.25) == {"FINISHED"}
    pixels = image_pixels(bpy.data.images[IMAGE])
    assert pixels[..., :3][pixels[..., 3] > 0].max() < 1e-6


def test_non_uniform_world_uses_its_mean_with_a_note():
    clear_scene()
    world = bpy.context.scene.world
    tree = node_tree(world)
    environment = tree.nodes.new("ShaderNodeTexEnvironment")
    image = bpy.data.images.new("Sky Map", 16, 8, float_buffer=True)
    pixels = np.ones((8, 16, 4), dtype=np.float32)
    pixels[4:, :, :3] = 2.0  # upper half brighter
    pixels[:4, :, :3] = 0.0
    image.pixels.foreach_set(pixels.ravel())
    environment.image = image
    tree.links.new(environment.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    quad_object("Floor", FLOOR, diffuse_material("White"))
    read = scene_io().read_scene(bpy.context)
    np.testing.assert_allclose(read.scene.sky, (1.0, 1.0, 1.0), rtol=1e-6)  # solid-angle mean
    assert any("Sky Map" in line for line in read.notes), read.notes
