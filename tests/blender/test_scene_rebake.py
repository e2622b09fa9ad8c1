"""Re-bakes stay consistent, and what a bake adds is found by its tag, never by its name."""
from __future__ import annotations

import bpy
import numpy as np
import pytest

from lightmap_probe import atlas, object_texels, our_modifiers, our_nodes, rendered_copies, tagged
from scripts.demo_scene import clear_scene, emission_material, quad_object
from test_lamps_textures_world import diffuse_material, set_world
from test_scene_kinds import bake, cube


def tiles_scene() -> None:
    """A downward emitter over four tiles at increasing distance, all sharing one material."""
    clear_scene()
    set_world()
    quad_object("Lamp", [(-0.5, -0.5, 1), (-0.5, 0.5, 1), (0.5, 0.5, 1), (0.5, -0.5, 1)],
                emission_material("Lamp", (1.0, 1.0, 1.0), 10.0))
    grey = diffuse_material("Grey", (0.5, 0.5, 0.5))
    for number, x in enumerate((0.0, 1.5, 3.0, 4.5)):
        quad_object(f"Tile {number}", [(x - 0.5, -0.5, 0), (x + 0.5, -0.5, 0), (x + 0.5, 0.5, 0), (x - 0.5, 0.5, 0)], grey)


def check_consistent() -> dict[str, float]:
    """Every shown copy reads texels of its own (no texel centre inside two copies' faces), and each
    baked object's mean radiance; objects without a lightmap show their own shading."""
    image = atlas()
    width, height = image.size
    owner = np.full((height, width), -1)
    means = {}
    for number, copy in enumerate(rendered_copies()):
        if not copy["shown"].any():
            continue
        assert copy["shown"].all(), copy["name"]
        mesh = copy["mesh"]
        mesh.calc_loop_triangles()
        triangles = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
        mesh.loop_triangles.foreach_get("loops", triangles)
        for a, b, c in copy["uv"][triangles.reshape(-1, 3)] * [width, height]:
            xs, ys = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
            area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
            e = [np.sign(area) * ((q[0] - o[0]) * (ys - o[1]) - (q[1] - o[1]) * (xs - o[0]))
                 for o, q in ((a, b), (b, c), (c, a))]
            inside = (e[0] > 1e-9) & (e[1] > 1e-9) & (e[2] > 1e-9)
            assert (owner[inside] == -1).all() or (owner[inside] == number).all(), copy["name"]
            owner[inside] = number
        means[copy["name"]] = float(object_texels(copy["object"])[:, :3].mean()) if copy["instancer"] is None else None
    return means


def test_rebake_after_hide_unhide_add_and_delete():
    tiles_scene()
    bake(spacing=0.1)
    first = check_consistent()
    assert first["Tile 0"] > first["Tile 1"] > first["Tile 2"] > first["Tile 3"] > 0

    bpy.data.objects["Tile 1"].hide_set(True)  # hidden: baked no more, its wiring goes
    bake(spacing=0.1)
    hidden = bpy.data.objects["Tile 1"]
    assert not our_modifiers(hidden) and "radiosity_baker_id" not in hidden and "radiosity_baker" not in hidden
    second = check_consistent()
    assert "Tile 1" not in second
    for name in ("Tile 0", "Tile 2", "Tile 3"):  # the same light, read from the re-packed atlas
        assert abs(second[name] / first[name] - 1) < 1e-6, (name, first[name], second[name])

    hidden.hide_set(False)
    bpy.data.objects.remove(bpy.data.objects["Tile 3"])
    quad_object("Tile 4", [(-2.0, -0.5, 0), (-1.0, -0.5, 0), (-1.0, 0.5, 0), (-2.0, 0.5, 0)],
                bpy.data.materials["Grey"])
    bake(spacing=0.1)
    third = check_consistent()
    assert set(third) == {"Lamp", "Tile 0", "Tile 1", "Tile 2", "Tile 4"}
    assert abs(third["Tile 1"] / first["Tile 1"] - 1) < 1e-6
    assert third["Tile 4"] == pytest.approx(third["Tile 1"], rel=0.05)  # the same distance on the other side
    assert len(tagged(bpy.data.objects, "carrier")) == 5  # the deleted tile's carrier went with it


def test_topology_changed_after_the_bake_shows_the_original_shading():
    """A mesh whose evaluated corners change after the bake (a modifier's level raised) no longer
    reads someone's texels: the writer stores nothing and the material shows its own shading."""
    tiles_scene()
    box = cube("Box", 0.4, (1.5, 1.5, 0.2), bpy.data.materials["Grey"])
    subsurf = box.modifiers.new("Subdivision", "SUBSURF")
    subsurf.levels = subsurf.render_levels = 1
    bake(spacing=0.1)
    copies = {c["name"]: c for c in rendered_copies()}
    assert copies["Box"]["shown"].all()
    subsurf.levels = 2
    copies = {c["name"]: c for c in rendered_copies()}
    assert not copies["Box"]["shown"].any()
    subsurf.levels = 1
    read = bpy.context.scene.radiosity
    subsurf.render_levels = 2
    bake(spacing=0.1)
    assert any("'Box': baked as the viewport shows it" in line and "2 render levels" in line
               for line in read.last_skipped.splitlines()), read.last_skipped


def user_things() -> dict:
    """The user's own nodes, node groups, UV layers, attributes, modifiers and images, as plain data."""
    materials = {}
    for material in bpy.data.materials:
        tree = material.node_tree
        if tree is None:
            continue
        mine = {n.name for n in our_nodes(material)}
        materials[material.name] = sorted((n.name, n.bl_idname, n.label) for n in tree.nodes if n.name not in mine)
    return {
        "materials": materials,
        "groups": sorted(g.name for g in bpy.data.node_groups if "radiosity_baker" not in g),
        "meshes": {m.name: ([uv.name for uv in m.uv_layers], sorted(a.name for a in m.attributes))
                   for m in bpy.data.meshes if "radiosity_baker" not in m},
        "modifiers": {o.name: [(m.name, m.type) for m in o.modifiers if m not in our_modifiers(o)]
                      for o in bpy.data.objects if o.get("radiosity_baker") != "carrier"},
        "images": sorted(i.name for i in bpy.data.images if "radiosity_baker" not in i),
    }


def test_the_users_things_named_like_ours_are_never_touched():
    """A user's node named 'Radiosity' and 'Radiosity Bake', a node group 'Radiosity Bake', a UV layer
    'RadiosityLightmap', a modifier 'Radiosity Lightmap', an attribute with our prefix and an image
    'Radiosity Lightmap', on baked and on hidden objects: a bake and Clear leave all of them as they were."""
    tiles_scene()
    grey = bpy.data.materials["Grey"]
    tree = grey.node_tree
    for name in ("Radiosity", "Radiosity Bake", "Radiosity Switch"):
        node = tree.nodes.new("ShaderNodeRGB")
        node.name = node.label = name
    user_group = bpy.data.node_groups.new("Radiosity Bake", "ShaderNodeTree")
    holder = tree.nodes.new("ShaderNodeGroup")
    holder.node_tree = user_group
    tile = bpy.data.objects["Tile 0"]
    tile.data.uv_layers.new(name="RadiosityLightmap")
    tile.data.attributes.new("radiosity_lightmap_0000abcd", "FLOAT_VECTOR", "CORNER")
    tile.modifiers.new("Radiosity Lightmap", "WEIGHTED_NORMAL")
    hidden = bpy.data.objects["Tile 2"]
    hidden.data.uv_layers.new(name="RadiosityLightmap")
    hidden.hide_set(True)
    bpy.data.images.new("Radiosity Lightmap", 4, 4)
    before = user_things()
    bake(spacing=0.1)
    assert user_things() == before
    assert atlas().name != "Radiosity Lightmap"  # ours got a suffixed name, the user's image kept its own
    assert len(our_nodes(grey)) == 1 and our_nodes(grey)[0].node_tree != user_group
    assert "RadiosityLightmap" in hidden.data.uv_layers
    bake(spacing=0.1)
    assert user_things() == before
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert user_things() == before
    assert not our_nodes(grey) and not tagged(bpy.data.node_groups, "shader") and not tagged(bpy.data.images, "atlas")
    assert bpy.data.images.get("Radiosity Lightmap") is not None and "radiosity_baker" not in bpy.data.images["Radiosity Lightmap"]
