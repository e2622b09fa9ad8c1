"""Everything Cycles renders takes part in the light: modifier stacks, curves, text, surfaces,
metaballs, collection instances, geometry-nodes and particle instances, linked duplicates and
mirrored objects, in one scene built here with bpy; each rule is asserted on what the scene reader
produces, on what the bake writes, and against Cycles' Diffuse bake of the same scene.
"""
from __future__ import annotations

import math
import sys

import bpy  # first: bmesh exists only once bpy is imported
import bmesh
import numpy as np
import pytest

from lightmap_probe import atlas, cycles_diffuse, pixels, rendered_copies, surface_mean, texel_mask
from scripts.demo_scene import clear_scene, mesh_object, quad_object
from test_lamps_textures_world import add_lamp, diffuse_material, set_world

SPACING = 0.1
CYCLES_SAMPLES = 256


def ops():
    return sys.modules["bl_ext.radiosity_test.radiosity_baker.operators"]


def bake(store: str = "radiosity", spacing: float = SPACING, threshold: float = 0.005) -> None:
    props = bpy.context.scene.radiosity
    props.quality = "CUSTOM"
    props.spacing = spacing
    if props.spacing > 0:
        props.resolution = 1 / props.spacing  # one lightmap texel per point
    props.threshold = threshold
    props.store = store
    assert bpy.ops.radiosity.bake() == {"FINISHED"}


def emission_only(name: str, strength: float) -> bpy.types.Material:
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # before 5.0
        material.use_nodes = True
    tree = material.node_tree
    for node in list(tree.nodes):
        tree.nodes.remove(node)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    emit = tree.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = strength
    tree.links.new(emit.outputs[0], out.inputs[0])
    return material


def cube(name: str, size: float, location, material, collection=None) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=size)
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    if material is not None:
        mesh.materials.append(material)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def wedge_mesh(name: str) -> bpy.types.Mesh:
    """An asymmetric solid (a ramp rising towards +x), so a mirrored copy is a different shape."""
    vertices = [(0, 0, 0), (0.6, 0, 0), (0.6, 0.4, 0), (0, 0.4, 0), (0.6, 0, 0.35), (0.6, 0.4, 0.35)]
    faces = [(0, 3, 2, 1), (0, 1, 4), (3, 5, 2), (1, 2, 5, 4), (0, 4, 5, 3)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(vertices, [], faces)
    mesh.update()
    return mesh


def kinds_scene() -> dict[str, bpy.types.Object]:
    """One object of each kind on a floor under a sun, plus an emissive text sign."""
    clear_scene()
    set_world()
    white = diffuse_material("White", (0.8, 0.8, 0.8))
    objects = {"Floor": quad_object("Floor", [(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)], white)}
    add_lamp("SUN", (0, 0, 5), (math.radians(25), math.radians(10), 0), energy=3.0, angle=math.radians(3))

    stack = cube("Stack", 0.4, (-2.0, -2.0, 0.2), white)
    mirror = stack.modifiers.new("Mirror", "MIRROR")
    mirror.use_axis = (False, True, False)
    mirror.mirror_object = objects["Floor"]  # mirrored about the floor's y = 0 line: a twin at y = +2
    array = stack.modifiers.new("Array", "ARRAY")
    array.count, array.relative_offset_displace = 2, (1.6, 0, 0)
    bevel = stack.modifiers.new("Bevel", "BEVEL")
    bevel.width, bevel.segments = 0.04, 2
    subsurf = stack.modifiers.new("Subdivision", "SUBSURF")
    subsurf.levels = subsurf.render_levels = 1
    objects["Stack"] = stack

    cut = cube("Cut", 0.6, (1.8, -1.8, 0.3), white)
    cutter = bpy.data.objects.new("Cutter", bpy.data.meshes.new("Cutter"))
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=12, v_segments=6, radius=0.35)
    bm.to_mesh(cutter.data)
    bm.free()
    cutter.location = (1.8, -1.55, 0.55)
    bpy.context.scene.collection.objects.link(cutter)
    cutter.hide_set(True)
    cutter.hide_render = True
    boolean = cut.modifiers.new("Boolean", "BOOLEAN")
    boolean.operation, boolean.object = "DIFFERENCE", cutter
    objects["Cut"] = cut

    curve = bpy.data.curves.new("Pipe", "CURVE")
    curve.dimensions = "3D"
    spline = curve.splines.new("POLY")
    spline.points.add(2)
    for point, co in zip(spline.points, [(-1.0, 1.0, 0.15), (0.0, 1.4, 0.15), (1.0, 1.0, 0.15)]):
        point.co = (*co, 1.0)
    spline.use_smooth = False  # the engine weighs light by face normals so far (corner normals are read)
    curve.bevel_depth, curve.bevel_resolution = 0.12, 2
    curve.use_fill_caps = True
    pipe = bpy.data.objects.new("Pipe", curve)
    curve.materials.append(white)
    bpy.context.scene.collection.objects.link(pipe)
    objects["Pipe"] = pipe

    text = bpy.data.curves.new("Sign", "FONT")
    text.body, text.size, text.extrude = "HI", 0.6, 0.04
    sign = bpy.data.objects.new("Sign", text)
    sign.location, sign.rotation_euler = (-0.4, -0.4, 0.7), (math.radians(90), 0, 0)
    text.materials.append(emission_only("Sign Glow", 4.0))
    bpy.context.scene.collection.objects.link(sign)
    objects["Sign"] = sign

    bpy.ops.surface.primitive_nurbs_surface_sphere_add(radius=0.25, location=(0.8, -0.3, 0.25))
    shell = bpy.context.object
    shell.name = "Shell"
    shell.data.materials.append(white)
    objects["Shell"] = shell

    ball = bpy.data.metaballs.new("Blob")
    element = ball.elements.new()
    element.radius = 0.35
    ball.resolution = ball.render_resolution = 0.08
    blob = bpy.data.objects.new("Blob", ball)
    blob.location = (-1.5, 0.0, 0.35)
    ball.materials.append(white)
    bpy.context.scene.collection.objects.link(blob)
    objects["Blob"] = blob

    props = bpy.data.collections.new("Props")  # rendered itself and through two instancers
    bpy.context.scene.collection.children.link(props)
    cube("Crate", 0.35, (0.3, 0.3, 0.175), white, props)
    for name, location in (("Props A", (2.2, 0.3, 0)), ("Props B", (2.2, 1.8, 0))):
        empty = bpy.data.objects.new(name, None)
        empty.instance_type, empty.instance_collection = "COLLECTION", props
        empty.location = location
        bpy.context.scene.collection.objects.link(empty)
        objects[name] = empty

    pebble = cube("Pebble", 0.3, (1.2, 2.4, 0.15), white)
    objects["Pebble"] = pebble
    scatter = mesh_object("Scatter", [(-0.3, -0.3, 0.3), (0.3, -0.3, 0.3), (0.3, 0.3, 0.3), (-0.3, 0.3, 0.3)],
                          [(0, 1, 2, 3)], white)
    scatter.location = (-2.3, 1.0, 0.0)
    tree = bpy.data.node_groups.new("Scatter Pebbles", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    group_in, group_out = tree.nodes.new("NodeGroupInput"), tree.nodes.new("NodeGroupOutput")
    on_points = tree.nodes.new("GeometryNodeInstanceOnPoints")
    info = tree.nodes.new("GeometryNodeObjectInfo")
    info.inputs["Object"].default_value = pebble
    info.inputs["As Instance"].default_value = True
    join = tree.nodes.new("GeometryNodeJoinGeometry")
    tree.links.new(group_in.outputs[0], on_points.inputs["Points"])
    tree.links.new(info.outputs["Geometry"], on_points.inputs["Instance"])
    tree.links.new(on_points.outputs[0], join.inputs[0])
    tree.links.new(group_in.outputs[0], join.inputs[0])
    tree.links.new(join.outputs[0], group_out.inputs[0])
    scatter.modifiers.new("Scatter", "NODES").node_group = tree
    objects["Scatter"] = scatter

    emitter = mesh_object("Emitter", [(-0.3, -0.3, 0), (0.3, -0.3, 0), (0.3, 0.3, 0), (-0.3, 0.3, 0)],
                          [(0, 1, 2, 3)], white)
    emitter.location = (-0.5, -2.3, 0.01)
    emitter.modifiers.new("Pebbles", "PARTICLE_SYSTEM")
    particles = emitter.particle_systems[0].settings
    particles.type, particles.count, particles.hair_length = "HAIR", 4, 0.1
    particles.render_type, particles.instance_object = "OBJECT", pebble
    particles.particle_size = 1.0
    objects["Emitter"] = emitter

    block = bpy.data.objects.new("Block", wedge_mesh("Wedge"))
    block.data.materials.append(white)
    block.location = (0.6, -1.2, 0)
    twin = bpy.data.objects.new("Block Twin", block.data)  # Alt+D: the same mesh
    twin.location = (0.2, 2.0, 0)
    mirrored = bpy.data.objects.new("Mirrored Block", block.data)
    mirrored.location, mirrored.scale = (-0.6, -1.2, 0), (-1, 1, 1)
    for obj in (block, twin, mirrored):
        bpy.context.scene.collection.objects.link(obj)
        objects[obj.name] = obj
    bare = cube("Bare", 0.3, (1.0, 0.2, 0.15), None)
    objects["Bare"] = bare
    bpy.context.view_layer.update()
    return objects


def read():
    return ops().scene_io.read_scene(bpy.context)


def accounts(scene_read) -> dict[str, tuple[str, str]]:
    return {a.name: (a.status, a.reason) for a in scene_read.accounts}


def test_every_kind_is_read_from_the_evaluated_scene():
    """Geometry comes from the evaluated depsgraph: modifier stacks applied, curves, text, surfaces
    and metaballs meshed, instances placed; every renderable object is accounted for."""
    objects = kinds_scene()
    scene_read = read()
    surfaces = {s.name: s for s in scene_read.scene.surfaces}
    # the whole stack: mirror x array x bevel x subdivision, as rendered (no reference to evaluated data
    # is kept past this line: the next test's fresh file frees it)
    rendered_faces = len(objects["Stack"].evaluated_get(bpy.context.evaluated_depsgraph_get()).data.polygons)
    assert surfaces["Stack"].patch_count == rendered_faces > 4 * 6 * 4
    np.testing.assert_allclose(np.sort(surfaces["Stack"].positions[:, 1])[[0, -1]], [-2.2, 2.2], atol=0.02)
    assert surfaces["Cut"].patch_count > 6  # the boolean's cut faces
    for name in ("Pipe", "Sign"):
        assert surfaces[name].patch_count > 20 and surfaces[name].lightmap
    assert surfaces["Sign"].emission.max() == pytest.approx(4.0 * math.pi)
    assert surfaces["Sign"].emission_sides == 2
    assert not surfaces["Shell"].lightmap and not surfaces["Blob"].lightmap
    assert surfaces["Blob"].patch_count > 50
    crates = [s for s in scene_read.scene.surfaces if s.name.endswith("/ Crate")]
    assert sorted(s.name for s in crates) == ["Props A / Crate", "Props B / Crate"]
    np.testing.assert_allclose(crates[1].positions.mean(axis=0) - crates[0].positions.mean(axis=0),
                               (0, 1.5, 0), atol=1e-6)
    assert crates[0].lightmap_uv is not None and crates[0].lightmap_size == crates[1].lightmap_size
    lighting_only = [s for s in scene_read.scene.surfaces if not s.lightmap]
    pebble_copies = [s for s in lighting_only if "Pebble" in s.name]
    assert sorted(s.name for s in pebble_copies) == ["Emitter / Pebble (4 copies)", "Scatter / Pebble (4 copies)"]
    assert any(s.name == "Bare" for s in lighting_only)
    np.testing.assert_allclose(next(s for s in lighting_only if s.name == "Bare").reflectance, 0.8)

    status = accounts(scene_read)
    for name in ("Floor", "Stack", "Cut", "Pipe", "Sign", "Pebble", "Scatter", "Emitter", "Block", "Block Twin",
                 "Mirrored Block", "Crate", "Props A / Crate", "Props B / Crate"):
        assert status[name][0] == "baked", (name, status.get(name))
    for name, words in (("Shell", "NURBS surface"), ("Blob", "metaball"), ("Bare", "no material"),
                        ("Emitter / Pebble (4 copies)", "particle"), ("Scatter / Pebble (4 copies)", "geometry-nodes")):
        assert status[name][0] == "lighting only" and words in status[name][1], (name, status[name])
    assert status["Cutter"] == ("excluded", "disabled in renders")
    # every renderable object of the view layer is in the account
    renderable = {o.name for o in bpy.context.view_layer.objects if o.type in ("MESH", "CURVE", "FONT", "SURFACE", "META")}
    named = {name.split(" (")[0].split(" / ")[-1] for name in status} | set(status)
    assert renderable <= named, renderable - named


def test_mirrored_copy_and_shading_normals():
    """The mirrored linked duplicate keeps its faces' fronts outward: reversed winding, so its
    geometric normals agree with the (inverse-transpose) shading normals; normals are unit."""
    kinds_scene()
    surfaces = {s.name: s for s in read().scene.surfaces}
    for name in ("Block", "Mirrored Block", "Stack", "Pipe"):
        surface = surfaces[name]
        p = surface.positions[np.maximum(surface.patch_corners, 0)]
        geometric = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        geometric /= np.linalg.norm(geometric, axis=1, keepdims=True)
        shading = surface.corner_normals[:, :3].mean(axis=1)
        assert (np.einsum("ij,ij->i", geometric, shading) > 0).mean() > 0.99, name
        used = surface.patch_corners >= 0
        np.testing.assert_allclose(np.linalg.norm(surface.corner_normals[used], axis=1), 1.0, atol=1e-5)
    block, mirrored = surfaces["Block"], surfaces["Mirrored Block"]
    # the wedge's top slopes up towards +x; mirrored, up towards -x: its normal's x flips sign
    top_block = block.corner_normals[-1, 0]
    top_mirrored = mirrored.corner_normals[-1, 0]
    assert top_block[0] == pytest.approx(-top_mirrored[0]) and top_block[2] == pytest.approx(top_mirrored[2])


@pytest.fixture(scope="module")
def baked_kinds(extension):
    """The kinds scene baked once (store radiosity: texels hold what Cycles' Diffuse bake writes),
    with Cycles' reference at two seeds; shared by the comparisons below."""
    bpy.ops.wm.read_homefile(app_template="")
    kinds_scene()
    bake("radiosity")
    ours = pixels(atlas())
    copies = rendered_copies()
    bpy.context.scene.radiosity.view = "ORIGINAL"
    first = cycles_diffuse(copies, CYCLES_SAMPLES, seed=1)
    second = cycles_diffuse(copies, CYCLES_SAMPLES, seed=2)
    plain = []  # bpy data dies with the next test's fresh file: keep arrays
    for copy in copies:
        mesh = copy["mesh"]
        mesh.calc_loop_triangles()
        tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
        mesh.loop_triangles.foreach_get("loops", tris)
        plain.append(dict(name=copy["name"], uv=copy["uv"], shown=copy["shown"], triangles=tris.reshape(-1, 3)))
    return dict(ours=ours, first=first, second=second, copies=plain,
                report=ops().bake.last_report(bpy.data.scenes["Scene"]))


def test_every_baked_copy_matches_cycles_per_object(baked_kinds):
    """Per baked copy, the mean of our texels against Cycles' Diffuse bake of the same scene, over
    the texels Cycles baked itself (alpha 1), within 3%.

    Why 3% holds for a correct bake: Cycles' own noise in an object's mean is measured from the two
    seeds (texel differences give each texel's sigma; the reference, the seeds' mean over N
    independent texels, has sigma_texel / sqrt(2 N)) and is asserted below 1% (measured 0.02-0.55%
    at 256 samples, the most on the 12 texels of the smallest cube), so three sigmas stay within
    1.7%. Our own error in an object's mean is the texel error that does not average out: a small
    object's texels straddle its contact line and shadow edges, where the footprint integrals leave
    up to ~1% (README's hard cases: contact and corners 0.2%, half-covered texels 0.7%). 1.7% + 1%
    is under 3%; measured: within 1.9% on every object (`pytest -s` prints them). Texels centred
    on an edge are left out (`texel_mask`): there Cycles and we may each take a different face.
    """
    ours, first, second = baked_kinds["ours"], baked_kinds["first"], baked_kinds["second"]
    size = (ours.shape[1], ours.shape[0])
    results = {}
    for copy in baked_kinds["copies"]:
        if not copy["shown"].any() or copy["name"] == "Sign":
            continue
        mask = texel_mask(copy["uv"], copy["triangles"], size)
        both = mask & (ours[..., 3] > 0) & (first[..., 3] > 0.5) & (second[..., 3] > 0.5)
        reference = 0.5 * (first + second)[both][:, :3].mean()
        # texels are independent samples: the reference mean's sigma from the seeds' texel differences
        sigma_texel = np.sqrt(np.mean((first - second)[both][:, :3] ** 2) / 2)
        noise = sigma_texel / np.sqrt(2 * both.sum()) / max(reference, 1e-12)
        mean = ours[both][:, :3].mean()
        results[copy["name"]] = (int(both.sum()), mean / reference - 1.0, noise)
    print({k: (n, round(100 * e, 2), round(100 * s, 2)) for k, (n, e, s) in results.items()})
    expected = {"Floor", "Stack", "Cut", "Pipe", "Pebble", "Scatter", "Emitter", "Block", "Block Twin",
                "Mirrored Block", "Crate", "Props A / Crate", "Props B / Crate"}
    assert expected <= set(results), expected - set(results)
    for name, (texels, error, noise) in results.items():
        assert texels >= 10, (name, texels)
        assert noise < 0.01, (name, noise)
        assert abs(error) < 0.03, (name, error, noise)


def test_the_emissive_sign_glows_and_lights_the_floor(baked_kinds):
    """The text sign's lightmap holds its emission (radiance 4), and its light reaches the floor:
    Cycles agrees on the floor texels in front of it (checked per object above); here the sign's own
    texels hold exactly its emission (it reflects nothing)."""
    ours = baked_kinds["ours"]
    sign = next(c for c in baked_kinds["copies"] if c["name"] == "Sign")
    mask = texel_mask(sign["uv"], sign["triangles"], (ours.shape[1], ours.shape[0])) & (ours[..., 3] > 0)
    np.testing.assert_allclose(ours[mask][:, :3], 4.0, rtol=1e-4)


def test_no_two_faces_share_texels(baked_kinds):
    """Across every shown copy (mirror halves, array copies, linked duplicates, collection copies),
    no texel centre lies strictly inside two faces' atlas triangles."""
    ours = baked_kinds["ours"]
    width, height = ours.shape[1], ours.shape[0]
    count = np.zeros((height, width), dtype=np.int64)
    for copy in baked_kinds["copies"]:
        if not copy["shown"].any():
            continue
        for a, b, c in copy["uv"][copy["triangles"]] * [width, height]:
            x0, y0 = np.floor(np.minimum(np.minimum(a, b), c)).astype(int)
            x1, y1 = np.ceil(np.maximum(np.maximum(a, b), c)).astype(int)
            xs, ys = np.meshgrid(np.arange(max(x0, 0), min(x1, width)) + 0.5, np.arange(max(y0, 0), min(y1, height)) + 0.5)
            area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
            sign = 1.0 if area > 0 else -1.0
            e = [sign * ((q[0] - o[0]) * (ys - o[1]) - (q[1] - o[1]) * (xs - o[0])) for o, q in ((a, b), (b, c), (c, a))]
            inside = (e[0] > 1e-9) & (e[1] > 1e-9) & (e[2] > 1e-9)
            count[ys[inside].astype(int), xs[inside].astype(int)] += 1
    assert count.max() == 1, np.argwhere(count > 1)[:5]
    assert (count > 0).sum() > 1000


def test_copies_show_only_their_own_light(baked_kinds):
    """The material shows the bake on the object and its collection copies (each through its own
    rectangle), never on particle or geometry-nodes copies, never on an object without material."""
    shown = {}
    for copy in baked_kinds["copies"]:
        shown.setdefault(copy["name"], []).append(bool(copy["shown"].all()))
    for name in ("Floor", "Stack", "Pipe", "Sign", "Block", "Block Twin", "Mirrored Block", "Crate",
                 "Props A / Crate", "Props B / Crate", "Pebble"):
        assert shown[name] == [True], (name, shown[name])
    for name in ("Scatter / Pebble", "Emitter / Pebble", "Shell", "Blob"):
        assert not any(shown[name]), (name, shown[name])
    crates = [next(c for c in baked_kinds["copies"] if c["name"] == name)["uv"]
              for name in ("Crate", "Props A / Crate", "Props B / Crate")]
    for i, a in enumerate(crates):  # the object and its two collection copies: three rectangles apart
        for b in crates[i + 1:]:
            assert a.min(axis=0)[0] > b.max(axis=0)[0] or b.min(axis=0)[0] > a.max(axis=0)[0] or \
                a.min(axis=0)[1] > b.max(axis=0)[1] or b.min(axis=0)[1] > a.max(axis=0)[1]
    lines = baked_kinds["report"]["accounts"]
    assert {line["status"] for line in lines} == {"baked", "lighting only", "excluded"}


def test_a_mirrored_transform_gives_the_same_light_as_its_unmirrored_twin():
    """A wedge and its linked duplicate mirrored by scale -1 in x, placed symmetrically under a sun
    straight above on a symmetric floor: each face sees the mirror image of its twin's light, so
    both lightmaps hold the same light over the surface. Compared as each object's mean over its
    surface (the lightmap read at three points of every render triangle, weighted by area): the two
    get separate xatlas layouts, so their texels sit at different places on the same gradients and
    border texels cover different shares of them (a plain mean over texels differed by 3%); the
    surface mean of the nearest texel then differs by the texel's quadrature error on each face,
    well under 1% at 0.05 m texels on faces 0.35-0.6 m wide (the kinds scene checks both against
    Cycles within 3%)."""
    clear_scene()
    set_world()
    white = diffuse_material("White", (0.8, 0.8, 0.8))
    quad_object("Floor", [(-2, -1, 0), (2, -1, 0), (2, 1, 0), (-2, 1, 0)], white)
    add_lamp("SUN", (0, 0, 5), (0, 0, 0), energy=3.0)
    mesh = wedge_mesh("Wedge")
    mesh.materials.append(white)
    plain = bpy.data.objects.new("Wedge", mesh)
    plain.location = (0.5, -0.2, 0)
    mirrored = bpy.data.objects.new("Mirrored Wedge", mesh)
    mirrored.location, mirrored.scale = (-0.5, -0.2, 0), (-1, 1, 1)
    for obj in (plain, mirrored):
        bpy.context.scene.collection.objects.link(obj)
    bake(spacing=0.05, threshold=1e-4)
    means = {obj.name: surface_mean(obj).mean() for obj in (plain, mirrored)}
    print(means)
    assert means["Mirrored Wedge"] == pytest.approx(means["Wedge"], rel=0.01)
    # and the faces turned away from the sun are not what is lit: a mirrored copy whose winding
    # were kept would face inwards and receive no direct light at all. Lit right, the ramp alone
    # (0.278 of the wedge's 0.872 m^2, facing the sun at cos 0.863) brings the surface mean
    # 0.8 x 3 x 0.863 x 0.278 / 0.872 / pi = 0.21; ask for half of that.
    assert means["Mirrored Wedge"] > 0.5 * 0.8 * 3.0 * 0.863 * 0.278 / 0.872 / math.pi


def test_render_flags_decide_what_takes_part():
    """As Cycles renders: a holdout and an Indirect Only collection's object light the others but are
    not seen (lighting only); an object invisible to diffuse rays or disabled for renders takes no
    part; a lamp disabled for renders does not shoot."""
    clear_scene()
    set_world()
    white = diffuse_material("White")
    quad_object("Floor", [(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], white)
    add_lamp("SUN", (0, 0, 3), energy=1.0)
    off = add_lamp("POINT", (0, 0, 1), energy=10.0)
    off.name, off.hide_render = "Render Off Lamp", True
    cube("Holdout", 0.3, (1, 1, 0.15), white).is_holdout = True
    hidden_side = bpy.data.collections.new("Indirect")
    bpy.context.scene.collection.children.link(hidden_side)
    cube("Indirect Box", 0.3, (-1, 1, 0.15), white, hidden_side)
    bpy.context.view_layer.layer_collection.children["Indirect"].indirect_only = True
    cube("No Diffuse", 0.3, (1, -1, 0.15), white).visible_diffuse = False
    cube("Render Off", 0.3, (-1, -1, 0.15), white).hide_render = True
    scene_read = read()
    status = accounts(scene_read)
    assert status["Holdout"][0] == "lighting only" and "holdout" in status["Holdout"][1]
    assert status["Indirect Box"][0] == "lighting only" and "Indirect Only" in status["Indirect Box"][1]
    assert status["No Diffuse"][0] == "excluded" and "Diffuse" in status["No Diffuse"][1]
    assert status["Render Off"] == ("excluded", "disabled in renders")
    assert status["Floor"][0] == "baked"
    assert [lamp.name for lamp in scene_read.scene.lamps] == ["Sun Lamp"]
    assert any("'Render Off Lamp': disabled in renders" in line for line in scene_read.notes), scene_read.notes
    names = {s.name for s in scene_read.scene.surfaces}
    assert names == {"Floor", "Holdout", "Indirect Box"}
