"""The bake operator on generated scenes: what it writes, re-bake, Clear, cancel and bad input."""
from __future__ import annotations

import math
import os
import sys

import bpy
import numpy as np
import pytest

from lightmap_probe import atlas, attribute_name, object_texels, our_modifiers, our_nodes, shown_coordinates
from scripts.demo_scene import (
    build_demo_scene,
    clear_scene,
    emission_material,
    mesh_object,
    principled_material,
    quad_object,
)

IMAGE = "Radiosity Lightmap"


def snapshot() -> dict:
    """Everything a bake may touch, as plain data, to compare files before and after."""
    return {
        "images": sorted(image.name for image in bpy.data.images),
        "materials": {
            m.name: (
                sorted(n.name for n in m.node_tree.nodes),
                sorted((link.from_node.name, link.from_socket.identifier, link.to_node.name, link.to_socket.identifier)
                       for link in m.node_tree.links),
                sorted(m.keys()),
            )
            for m in bpy.data.materials if m.node_tree is not None
        },
        "meshes": {
            me.name: ([uv.name for uv in me.uv_layers], me.uv_layers.active_index,
                      [uv.active_render for uv in me.uv_layers], sorted(me.keys()), sorted(a.name for a in me.attributes))
            for me in bpy.data.meshes
        },
        "objects": {o.name: ([(s.link, s.material.name if s.material else None) for s in o.material_slots],
                             sorted(o.keys()), [(m.name, m.type) for m in o.modifiers])
                    for o in bpy.data.objects},
        "node_groups": sorted(g.name for g in bpy.data.node_groups),
    }


def lit_pair_scene(shared: bool = True) -> None:
    """A downward emitter over two floor tiles at different distances, sharing one material,
    plus a mesh of a triangle, a quad and a hexagon n-gon with an existing UV layer."""
    clear_scene()
    grey = principled_material("Grey", (0.5, 0.5, 0.5))
    other = grey if shared else principled_material("Grey 2", (0.5, 0.5, 0.5))
    light = emission_material("Lamp", (1.0, 1.0, 1.0), 10.0)
    quad_object("Lamp", [(-0.5, -0.5, 1), (-0.5, 0.5, 1), (0.5, 0.5, 1), (0.5, -0.5, 1)], light)
    quad_object("Near Tile", [(-0.5, -0.5, 0), (0.5, -0.5, 0), (0.5, 0.5, 0), (-0.5, 0.5, 0)], grey)
    quad_object("Far Tile", [(3.5, -0.5, 0), (4.5, -0.5, 0), (4.5, 0.5, 0), (3.5, 0.5, 0)], other)
    hexagon = [(1.5 + 0.4 * math.cos(a), 0.4 * math.sin(a), 0.0) for a in np.linspace(0, 2 * math.pi, 7)[:-1]]
    vertices = hexagon + [(2.2, -0.5, 0), (2.8, -0.5, 0), (2.8, 0.5, 0), (2.2, 0.5, 0), (2.9, -0.5, 0), (3.3, 0, 0)]
    faces = [tuple(range(6)), (6, 7, 8, 9), (7, 10, 11)]
    obj = mesh_object("Mixed Faces", vertices, faces, grey)
    obj.data.uv_layers.new(name="UVMap")


def bake(spacing: float = 0.1, **kwargs) -> set[str]:
    """Bake with texels holding radiosity (what Cycles' Diffuse bake writes, the tests' reference)."""
    props = bpy.context.scene.radiosity
    props.quality = "CUSTOM"
    props.spacing = spacing
    if props.spacing > 0:
        props.resolution = 1 / props.spacing  # one lightmap texel per point
    props.threshold = 0.02
    props.store = "radiosity"
    return bpy.ops.radiosity.bake(**kwargs)


def object_mean_radiance(obj: bpy.types.Object) -> float:
    """Mean baked radiance over the atlas texels inside the object's own rendered faces."""
    return float(object_texels(obj)[:, :3].mean())


def test_extension_is_installed_from_the_zip(extension):
    assert extension.__name__.startswith("bl_ext.")
    assert hasattr(bpy.types.Scene, "radiosity")
    assert hasattr(bpy.ops.radiosity, "bake")


def test_the_zip_bundles_embree_and_xatlas_but_not_dask(extension_zip):
    import zipfile

    wheels = [name.rsplit("/", 1)[-1] for name in zipfile.ZipFile(extension_zip).namelist() if name.endswith(".whl")]
    assert any(w.startswith("embreex-") for w in wheels) and any(w.startswith("xatlas-") for w in wheels)
    assert not [w for w in wheels if w.split("-")[0] in ("dask", "distributed", "cloudpickle", "tornado")], wheels


def test_bake_writes_image_coordinates_and_nodes():
    lit_pair_scene()
    mixed = bpy.data.objects["Mixed Faces"]
    before_uv = [uv.name for uv in mixed.data.uv_layers]
    assert bake() == {"FINISHED"}

    image = atlas()
    assert image.name == IMAGE and image.is_float and image.packed_file is not None
    assert "linear" in image.colorspace_settings.name.lower()
    assert image.size[0] > 0 and image.size[1] > 0
    report = bpy.context.scene.radiosity
    assert report.last_elements > 0 and report.last_seconds > 0
    assert report.last_solve.split()[0].isdigit() and int(report.last_solve.split()[0]) > 0

    depsgraph = bpy.context.evaluated_depsgraph_get()
    ids = set()
    for name in ("Lamp", "Near Tile", "Far Tile", "Mixed Faces"):
        obj = bpy.data.objects[name]
        mine = our_modifiers(obj)
        assert len(mine) == 1 and obj.modifiers[-1] == mine[0]  # one, at the end of the stack
        evaluated = obj.evaluated_get(depsgraph).data
        values = np.empty(len(evaluated.loops) * 3, dtype=np.float32)
        evaluated.attributes[attribute_name()].data.foreach_get("vector", values)
        uv, shown = shown_coordinates(values.reshape(-1, 3), len(evaluated.loops), obj, None)
        assert shown.all() and np.all((uv >= 0) & (uv <= 1)) and np.ptp(uv) > 0
        ids.add(obj["radiosity_baker_id"])
        assert not obj.data.uv_layers.get("RadiosityLightmap")  # nothing is written into the user's mesh
    assert len(ids) == 4
    assert [uv.name for uv in mixed.data.uv_layers] == before_uv
    assert mixed.data.uv_layers.active.name == "UVMap" and mixed.data.uv_layers["UVMap"].active_render

    for material in (bpy.data.materials["Grey"], bpy.data.materials["Lamp"]):
        tree = material.node_tree
        nodes = our_nodes(material)
        assert len(nodes) == 1
        output = tree.get_output_node("CYCLES")
        assert output.inputs["Surface"].links[0].from_node == nodes[0]
        assert nodes[0].node_tree.nodes["Lightmap"].image == image
    # the lamp's original Emission shader is still wired into the group's "original" side
    lamp_group = our_nodes(bpy.data.materials["Lamp"])[0]
    assert lamp_group.inputs["Shader"].links[0].from_node.bl_idname == "ShaderNodeEmission"
    group = lamp_group.node_tree
    assert group.nodes["Show Bake"].outputs[0].default_value == 1.0
    bpy.context.scene.radiosity.view = "ORIGINAL"
    assert group.nodes["Show Bake"].outputs[0].default_value == 0.0
    bpy.ops.radiosity.set_view(mode="DIFFUSE")
    assert group.nodes["Show Bake"].outputs[0].default_value == 1.0
    assert group.nodes["Show Diffuse"].outputs[0].default_value == 1.0


def test_invoke_runs_synchronously_in_background():
    assert bpy.app.background
    lit_pair_scene()
    bpy.context.scene.radiosity.quality = "DRAFT"
    assert bpy.ops.radiosity.bake("INVOKE_DEFAULT") == {"FINISHED"}
    assert atlas() is not None and not bpy.context.scene.radiosity.is_baking


def test_objects_sharing_a_material_show_their_own_lighting():
    lit_pair_scene(shared=True)
    assert bake() == {"FINISHED"}
    near = object_mean_radiance(bpy.data.objects["Near Tile"])
    far = object_mean_radiance(bpy.data.objects["Far Tile"])
    assert near > 5 * far > 0


def test_rebake_updates_in_place():
    lit_pair_scene()
    assert bake() == {"FINISHED"}
    first = snapshot()
    image_count = len(bpy.data.images)
    assert bake(spacing=0.08) == {"FINISHED"}
    assert snapshot() == first
    assert len(bpy.data.images) == image_count


def test_clear_restores_the_file():
    lit_pair_scene()
    before = snapshot()
    assert bake() == {"FINISHED"}
    assert snapshot() != before
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert snapshot() == before
    assert IMAGE not in bpy.data.images
    assert not [o for o in bpy.data.objects if o.get("radiosity_baker")]
    # Clear then bake again works too
    assert bake() == {"FINISHED"}


@pytest.mark.parametrize("after_checks, at, phase", [(0, "", "checks"), (-1, "lightmap UVs", "Preparing: lightmap UVs"),
                                                     (-1, "form factors", "Bounces: form factors")])
def test_cancel_leaves_the_file_as_it_was(after_checks, at, phase):
    """Cancelled before any work, while preparing, and while the solver assembles its factors."""
    lit_pair_scene()
    assert bake() == {"FINISHED"}  # a previous bake must survive the cancelled one untouched
    before = snapshot()
    image = atlas()
    pixels = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(pixels)
    assert bake(spacing=0.05, cancel_after_checks=after_checks, cancel_at=at) == {"CANCELLED"}
    assert sys.modules["bl_ext.radiosity_test.radiosity_baker.operators.bake"].bakes.last.cancelled_in.startswith(phase)
    assert snapshot() == before
    again = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(again)
    np.testing.assert_array_equal(pixels, again)


def test_an_xatlas_hang_is_survived_and_a_second_fails_leaving_the_file(monkeypatch):
    """The operator, in this process as a script or a test calls it: an injected hang in the lightmap
    UVs' child process (atlas_worker.py) is retried in a fresh child; two in a row fail with one
    line naming the object, and the file keeps the previous bake untouched."""
    lit_pair_scene()
    monkeypatch.setenv("RADIOSITY_ATLAS_DEADLINE", "3")
    monkeypatch.setenv("RADIOSITY_ATLAS_HANGS", "1")
    assert bake() == {"FINISHED"}
    before = snapshot()
    monkeypatch.setenv("RADIOSITY_ATLAS_HANGS", "2")
    with pytest.raises(RuntimeError, match="object '.*xatlas.*twice"):
        bake(spacing=0.05)
    assert snapshot() == before


def test_demo_scene_bakes():
    build_demo_scene()
    assert bake(spacing=0.25) == {"FINISHED"}
    assert len(bpy.context.scene.radiosity.last_effects.splitlines()) >= 1


def test_objects_without_faces_or_materials_are_accounted_for():
    """A mesh without material lights and shadows as Cycles' default grey (it has no material to show a
    lightmap in); a mesh without faces takes no part; the panel lists both."""
    lit_pair_scene()
    mesh_object("Bare", [(0, 0, 3), (1, 0, 3), (1, 1, 3)], [(0, 1, 2)], None)
    mesh_object("Points Only", [(0, 0, 3), (1, 0, 3)], [], principled_material("Unused", (1, 1, 1)))
    assert bake() == {"FINISHED"}
    not_baked = bpy.context.scene.radiosity.last_not_baked
    assert "'Bare': lighting only, no material" in not_baked
    assert "'Points Only': excluded, no faces" in not_baked
    assert not our_modifiers(bpy.data.objects["Bare"])


def _no_light():
    lit_pair_scene()
    bpy.data.objects.remove(bpy.data.objects["Lamp"])
    bpy.context.scene.world = None  # the home file's grey world would light the scene as a sky


def _only_hidden():
    lit_pair_scene()
    for obj in bpy.context.scene.objects:
        obj.hide_set(True)


def _nan_geometry():
    lit_pair_scene()
    bpy.data.objects["Far Tile"].data.vertices[0].co = (math.nan, 0.0, 0.0)


def _zero_area():
    lit_pair_scene()
    quad_object("Flat Spot", [(2, 2, 0)] * 4, bpy.data.materials["Grey"])


def _bad_spacing():
    lit_pair_scene()


@pytest.mark.parametrize("make, spacing, words", [
    (_no_light, 0.1, ["emit", "lamp", "world"]),
    (_only_hidden, 0.1, ["visible", "Lamp"]),
    (_nan_geometry, 0.1, ["Far Tile"]),
    (_bad_spacing, 0.0, ["spacing"]),
    (_bad_spacing, -1.0, ["spacing"]),
    (_bad_spacing, 1e-5, ["spacing", "GiB"]),
], ids=["no-light", "only-hidden", "nan", "spacing-zero", "spacing-negative", "out-of-memory"])
def test_bad_input_is_refused_before_any_change(make, spacing, words):
    make()
    before = snapshot()
    with pytest.raises(RuntimeError) as error:
        bake(spacing=spacing)
    message = str(error.value)
    for word in words:
        assert word.lower() in message.lower(), message
    assert snapshot() == before


def test_an_object_with_no_area_is_skipped_and_the_rest_bakes():
    _zero_area()
    assert bake() == {"FINISHED"}
    report = sys.modules["bl_ext.radiosity_test.radiosity_baker.operators.bake"].last_report(bpy.context.scene)
    assert any("Flat Spot" in line for line in report["skipped"]), report["skipped"]
    assert "Flat Spot" not in [entry["name"] for entry in report["objects"]]


def test_save_exr_beside_a_saved_blend(tmp_path):
    lit_pair_scene()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    bpy.context.scene.radiosity.save_exr = True
    assert bake() == {"FINISHED"}
    exr = tmp_path / "radiosity" / "Radiosity_Lightmap.exr"
    assert exr.exists() and exr.read_bytes()[:4] == b"\x76\x2f\x31\x01"
    assert atlas().packed_file is not None


class _Reports:
    def __init__(self):
        self.lines = []

    def report(self, kind, text):
        self.lines.append((set(kind), text))


def test_process_job_bakes_and_cancels(extension):
    """The modal operator's path without a window: the engine in a child process, writes in this thread."""
    ops = extension.operators
    lit_pair_scene()
    read = ops.scene_io.read_scene(bpy.context)
    settings = bpy.context.scene.radiosity.to_settings(bpy.context.view_layer)

    job = ops.bake.BakeJob(read, settings)
    job.start()
    assert job.wait(timeout=120)
    assert job.error is None and "Radiosity" in job.status()
    reports = _Reports()
    assert ops.bake._finish(bpy.context, job, reports) == {"FINISHED"}
    assert atlas() is not None

    before = snapshot()
    job = ops.bake.BakeJob(ops.scene_io.read_scene(bpy.context), settings)
    job.cancel()  # what Esc and the Cancel button do
    job.start()
    assert job.wait(timeout=120)
    assert ops.bake._finish(bpy.context, job, reports) == {"CANCELLED"}
    assert "cancelled" in reports.lines[-1][1]
    assert snapshot() == before


def test_effect_overrides_reach_the_engine_and_the_report():
    """The sidebar's effect settings override the automatic decisions, and the panel's report says so."""
    lit_pair_scene()
    props = bpy.context.scene.radiosity
    props.colour = "off"
    props.interreflection = "off"
    assert bake(spacing=0.2) == {"FINISHED"}
    effects = props.last_effects.splitlines()
    assert any(line.startswith("colour: off (forced)") for line in effects)
    assert any(line.startswith("interreflection: off (forced)") for line in effects)
    assert any(line.startswith("occlusion: ") and "(auto)" in line for line in effects)


def test_quality_presets_follow_the_scene_size(extension):
    """A preset's spacing and lightmap texel size are fractions of the visible meshes' diagonal: the
    same scene ten times larger bakes at ten times both; Custom starts from the preset it leaves,
    and editing a value by hand switches to Custom."""
    lit_pair_scene()
    view_layer = bpy.context.view_layer
    view_layer.update()  # as after any edit in the UI: the layer lists the new objects
    props = bpy.context.scene.radiosity
    draft = extension.radiosity_addon.estimates.preset("DRAFT")
    props.quality = "DRAFT"
    diagonal = extension.operators.scene_io.scene_extent(view_layer)[1]
    assert diagonal > 4.0  # the tiles span x = -0.5 .. 4.5
    settings = props.to_settings(view_layer)
    assert settings.spacing == pytest.approx(diagonal / draft.texels_per_diagonal, rel=1e-6)
    assert settings.texel_size == pytest.approx(diagonal / draft.lightmap_per_diagonal, rel=1e-6)
    for obj in bpy.data.objects:
        obj.scale = (10.0, 10.0, 10.0)
        obj.location = 10.0 * obj.location
    view_layer.update()
    settings = props.to_settings(view_layer)
    assert settings.spacing == pytest.approx(10.0 * diagonal / draft.texels_per_diagonal, rel=1e-6)
    assert settings.texel_size == pytest.approx(10.0 * diagonal / draft.lightmap_per_diagonal, rel=1e-6)
    assert settings.threshold == draft.threshold
    props.quality = "CUSTOM"  # starts from Draft, as it is for the scene now
    custom = props.to_settings(view_layer)
    assert (custom.spacing, custom.texel_size, custom.threshold) == pytest.approx((settings.spacing, settings.texel_size,
                                                                                   settings.threshold), rel=1e-6)
    props.quality = "DRAFT"
    props.spacing = 0.3
    assert props.quality == "CUSTOM" and props.to_settings(view_layer).spacing == pytest.approx(0.3)
    props.quality = "DRAFT"
    props.resolution = 25.0
    assert props.quality == "CUSTOM" and props.to_settings(view_layer).texel_size == pytest.approx(0.04)
    # The Error Bound field is the threshold in percent, as the preset's row and Last Bake write it
    props.quality = "DRAFT"
    props.error_bound = 0.5
    assert props.quality == "CUSTOM" and props.threshold == pytest.approx(0.005)
    props.threshold = 0.02
    assert props.error_bound == pytest.approx(2.0)


class _Layout:
    """Stands in for a panel's UILayout (there is no window in background mode): records labels."""

    def __init__(self, labels: list[str]) -> None:
        self.labels = labels

    def __getattr__(self, name):
        if name in ("column", "row", "box", "grid_flow", "split"):
            return lambda *args, **kwargs: self
        if name == "label":
            return lambda text="", **kwargs: self.labels.append(text)
        return lambda *args, **kwargs: None


def test_panels_draw_the_estimate_and_the_error_bound(extension):
    """The sidebar before a bake shows the estimated points (surface area / spacing^2) and time,
    and after it the error bound from the residual."""
    lit_pair_scene()
    bpy.context.view_layer.update()
    props = bpy.context.scene.radiosity
    props.quality = "DRAFT"
    estimates = extension.radiosity_addon.estimates
    area, _, stats = extension.operators.scene_io.scene_extent(bpy.context.view_layer)
    resolved = props.resolve(bpy.context.view_layer)
    panel = extension.ui.panel
    labels: list[str] = []
    fake = type("Panel", (), {"layout": _Layout(labels)})()
    panel.RADIOSITY_PT_bake.draw(fake, bpy.context)
    assert stats.area == pytest.approx(area) and stats.patches == 3 + 4 + 1 + 1  # the lamp and two tiles, a hexagon's fan, a quad, a triangle
    counts = estimates.estimate_counts(stats, resolved.spacing, resolved.texel_size)
    assert labels[labels.index("Texels") + 1] == f"about {counts.texels:,}", labels
    assert labels[labels.index("Points") + 1] == f"about {counts.elements:,}", labels
    throughput = extension.operators.properties.throughput()
    ratios = list(throughput.ratios)
    assert labels[labels.index("Time") + 1] == estimates.duration_range(*throughput.seconds(counts)), labels
    assert bake() == {"FINISHED"}
    assert len(throughput.ratios) == min(len(ratios) + 1, estimates.REMEMBERED_BAKES)  # the machine learnt its speed
    assert os.path.isfile(throughput.path)
    labels.clear()
    panel.RADIOSITY_PT_report.draw(fake, bpy.context)
    assert labels[labels.index("Error Bound") + 1] == f"{100 * props.last_residual:.2g}%", labels
    assert "Not baked" not in labels  # every object of this scene got a lightmap
    mesh_object("Bare", [(0, 0, 3), (1, 0, 3), (1, 1, 3)], [(0, 1, 2)], None)
    assert bake() == {"FINISHED"}
    labels.clear()
    panel.RADIOSITY_PT_report.draw(fake, bpy.context)
    assert "Not baked" in labels and any(label.startswith("'Bare': lighting only") for label in labels), labels
