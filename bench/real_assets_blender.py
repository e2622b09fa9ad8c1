"""The Blender side of bench/real_assets.py (runs inside the bpy module, one stage per process):
setting an asset up and reading it with the extension, Cycles' comparison bake, and the pictures.
The furnished room the benchmark always measures is built here."""
from __future__ import annotations

import dataclasses
import math
import pickle
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import bpy
import numpy as np
from mathutils import Vector

from bench.real_assets_scenes import (
    BOUNCE_ONLY,
    LUMINANCE,
    SETUPS,
    asset_key,
    flattened,
    scene_from_plain,
    scene_to_plain,
)

ROOT = Path(__file__).resolve().parents[1]

GREY = (0.8, 0.8, 0.8)  # Cycles' default surface colour, given to meshes without a material


def _extension():
    from scripts.bake_worker import load_extension  # the repo's extension, registered

    module = load_extension()
    return module, sys.modules[module.__name__ + ".operators.scene_io"], sys.modules[module.__name__ + ".operators.result_io"]


def _diffuse_material(name: str, colour) -> bpy.types.Material:
    material = bpy.data.materials.new(name)
    if material.node_tree is None:
        material.use_nodes = True
    tree = material.node_tree
    for node in list(tree.nodes):
        tree.nodes.remove(node)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (*colour, 1.0)
    tree.links.new(diffuse.outputs["BSDF"], out.inputs["Surface"])
    material.diffuse_color = (*colour, 1.0)
    return material


# ---------------------------------------------------------------- the furnished room


def _object(name: str, vertices, faces, material, smooth: bool = False) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(map(float, v)) for v in vertices], [], [tuple(int(i) for i in f) for f in faces])
    mesh.update()
    mesh.polygons.foreach_set("use_smooth", np.full(len(mesh.polygons), smooth))
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _box(name: str, low, high, material) -> bpy.types.Object:
    (x0, y0, z0), (x1, y1, z1) = low, high
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return _object(name, v, faces, material)


def _revolved(name: str, profile, centre, material, segments: int = 32) -> bpy.types.Object:
    """A smooth-shaded surface of revolution about the vertical through `centre`: profile (r, z) pairs."""
    verts, faces = [], []
    for r, z in profile:
        for k in range(segments):
            a = 2 * math.pi * k / segments
            verts.append((centre[0] + r * math.cos(a), centre[1] + r * math.sin(a), centre[2] + z))
    for i in range(len(profile) - 1):
        for k in range(segments):
            a, b = i * segments + k, i * segments + (k + 1) % segments
            faces.append((a, b, b + segments, a + segments))
    return _object(name, verts, faces, material, smooth=True)


def _sphere(name: str, centre, radius: float, material, rings: int = 16) -> bpy.types.Object:
    profile = [(radius * math.sin(math.pi * i / rings) + 1e-4, -radius * math.cos(math.pi * i / rings)) for i in range(rings + 1)]
    return _revolved(name, profile, centre, material)


def _torus(name: str, centre, major: float, minor: float, material, segments: int = 48, sides: int = 12) -> bpy.types.Object:
    verts, faces = [], []
    for i in range(segments):
        a = 2 * math.pi * i / segments
        for j in range(sides):
            b = 2 * math.pi * j / sides
            r = major + minor * math.cos(b)
            verts.append((centre[0] + r * math.cos(a), centre[1] + r * math.sin(a), centre[2] + minor * math.sin(b)))
    for i in range(segments):
        for j in range(sides):
            a, b = i * sides + j, i * sides + (j + 1) % sides
            c, d = ((i + 1) % segments) * sides + (j + 1) % sides, ((i + 1) % segments) * sides + j
            faces.append((a, d, c, b))
    return _object(name, verts, faces, material, smooth=True)


def build_room() -> None:
    """A 6 x 5 x 3 m room with 0.15 m walls, a window in the north wall, a table with four chairs, a
    shelf unit, a sofa of boxes, a vase, bowl, ball and ring (smooth-shaded), and a ceiling lamp."""
    m = {name: _diffuse_material(name, c) for name, c in (
        ("plaster", (0.8, 0.78, 0.74)), ("floor", (0.45, 0.33, 0.22)), ("wood", (0.55, 0.38, 0.22)),
        ("fabric", (0.25, 0.35, 0.6)), ("cushion", (0.7, 0.3, 0.25)), ("ceramic", (0.85, 0.85, 0.8)), ("green", (0.3, 0.55, 0.3)))}
    w, d, h, t = 3.0, 2.5, 3.0, 0.15
    _box("floor", (-w - t, -d - t, -t), (w + t, d + t, 0), m["floor"])
    _box("ceiling", (-w - t, -d - t, h), (w + t, d + t, h + t), m["plaster"])
    _box("wall_south", (-w - t, -d - t, 0), (w + t, -d, h), m["plaster"])
    _box("wall_west", (-w - t, -d, 0), (-w, d, h), m["plaster"])
    _box("wall_east", (w, -d, 0), (w + t, d, h), m["plaster"])
    # north wall with a window 1.8 wide, from 0.9 to 2.3 m high
    _box("wall_north_left", (-w - t, d, 0), (-0.9, d + t, h), m["plaster"])
    _box("wall_north_right", (0.9, d, 0), (w + t, d + t, h), m["plaster"])
    _box("wall_north_below", (-0.9, d, 0), (0.9, d + t, 0.9), m["plaster"])
    _box("wall_north_above", (-0.9, d, 2.3), (0.9, d + t, h), m["plaster"])
    # table and chairs
    _box("table_top", (-1.2, -0.5, 0.72), (0.4, 0.4, 0.77), m["wood"])
    for i, (x, y) in enumerate(((-1.15, -0.45), (0.3, -0.45), (-1.15, 0.3), (0.3, 0.3))):
        _box(f"table_leg{i}", (x, y, 0), (x + 0.06, y + 0.06, 0.72), m["wood"])
    for i, (x, y, back) in enumerate(((-0.9, -0.95, -1), (0.0, -0.95, -1), (-0.9, 0.85, 1), (0.0, 0.85, 1))):
        _box(f"chair{i}_seat", (x - 0.2, y - 0.2, 0.42), (x + 0.2, y + 0.2, 0.46), m["wood"])
        yb = y + back * 0.17
        _box(f"chair{i}_back", (x - 0.2, min(yb, yb + back * 0.04), 0.46), (x + 0.2, max(yb, yb + back * 0.04), 0.9), m["wood"])
        for j, (dx, dy) in enumerate(((-0.19, -0.19), (0.15, -0.19), (-0.19, 0.15), (0.15, 0.15))):
            _box(f"chair{i}_leg{j}", (x + dx, y + dy, 0), (x + dx + 0.04, y + dy + 0.04, 0.42), m["wood"])
    # shelf unit against the west wall
    _box("shelf_side0", (-3.0, 1.0, 0), (-2.65, 1.03, 2.0), m["wood"])
    _box("shelf_side1", (-3.0, 2.2, 0), (-2.65, 2.23, 2.0), m["wood"])
    for k, z in enumerate((0.05, 0.55, 1.05, 1.55, 1.97)):
        _box(f"shelf_board{k}", (-3.0, 1.03, z), (-2.65, 2.2, z + 0.03), m["wood"])
    for k in range(6):  # books
        _box(f"book{k}", (-2.95, 1.1 + 0.12 * k, 0.58), (-2.72, 1.18 + 0.12 * k, 0.8 + 0.03 * (k % 3)), m["cushion" if k % 2 else "green"])
    # sofa against the south wall
    _box("sofa_base", (0.8, -2.45, 0), (2.8, -1.6, 0.4), m["fabric"])
    _box("sofa_back", (0.8, -2.45, 0.4), (2.8, -2.2, 0.85), m["fabric"])
    _box("sofa_arm0", (0.8, -2.2, 0.4), (1.0, -1.6, 0.6), m["fabric"])
    _box("sofa_arm1", (2.6, -2.2, 0.4), (2.8, -1.6, 0.6), m["fabric"])
    _box("sofa_cushion0", (1.02, -2.18, 0.4), (1.78, -1.62, 0.52), m["cushion"])
    _box("sofa_cushion1", (1.82, -2.18, 0.4), (2.58, -1.62, 0.52), m["cushion"])
    # smooth-shaded things
    _revolved("vase", [(0.06, 0), (0.11, 0.05), (0.12, 0.14), (0.08, 0.25), (0.05, 0.32), (0.07, 0.36)], (-0.8, 0.0, 0.77), m["ceramic"])
    _revolved("bowl", [(0.05, 0), (0.12, 0.02), (0.17, 0.06), (0.19, 0.1)], (0.05, -0.1, 0.77), m["green"])
    _sphere("ball", (2.2, 1.6, 0.25), 0.25, m["cushion"])
    _torus("ring", (1.6, 0.9, 0.05), 0.3, 0.05, m["ceramic"])
    _revolved("lamp_shade", [(0.35, 0.0), (0.25, 0.25)], (-0.4, 0.0, 2.45), m["ceramic"])
    lamp = bpy.data.lights.new("ceiling_lamp", "POINT")
    lamp.energy = 120.0
    lamp.shadow_soft_size = 0.08
    obj = bpy.data.objects.new("ceiling_lamp", lamp)
    obj.location = (-0.4, 0.0, 2.55)
    bpy.context.scene.collection.objects.link(obj)


# ---------------------------------------------------------------- stages


def _camera(scene, location, target, lens) -> None:
    cam = bpy.data.objects.new("bench_camera", bpy.data.cameras.new("bench_camera"))
    scene.collection.objects.link(cam)
    cam.location = location
    cam.rotation_euler = (Vector(target) - Vector(location)).to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = lens
    cam.data.clip_start = 0.01
    scene.camera = cam


def _light(scene, setting: dict) -> None:
    strength, direction, angle = setting["sun"]
    sun = bpy.data.lights.new("bench_sun", "SUN")
    sun.energy = strength
    sun.angle = math.radians(angle)
    obj = bpy.data.objects.new("bench_sun", sun)
    obj.rotation_euler = Vector(direction).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(obj)
    world = bpy.data.worlds.new("bench_sky")
    if world.node_tree is None:
        world.use_nodes = True
    background = world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (*setting["sky"], 1.0)
    background.inputs["Strength"].default_value = 1.0
    scene.world = world


def set_up(path: str) -> dict:
    """A new file holding the asset (imported, or the room built), a grey diffuse material on meshes
    without one, its sun, sky and camera; returns its setting (SETUPS)."""
    name = asset_key(path)
    setting = SETUPS.get(name, SETUPS["helmet"])
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    if name == "room":
        build_room()
    else:
        bpy.ops.import_scene.gltf(filepath=str(Path(path).resolve()))
    grey = None
    for obj in scene.objects:
        if obj.type == "MESH" and not any(slot.material for slot in obj.material_slots):
            grey = grey or _diffuse_material("bench_grey", GREY)
            obj.data.materials.append(grey)
    _light(scene, setting)
    _camera(scene, *setting["camera"])
    return setting


def stage_setup(path: str, work: Path) -> dict:
    """Set the asset up, save work/asset.blend, read it with the extension, and pickle the engine
    Scene with what the panel computes (its area and diagonal)."""
    set_up(path)
    _, scene_io, _ = _extension()
    start = time.perf_counter()
    read = scene_io.read_scene(bpy.context)
    seconds = time.perf_counter() - start
    area, diagonal, stats = scene_io.scene_extent(bpy.context.view_layer)
    bpy.ops.wm.save_as_mainfile(filepath=str(work / "asset.blend"))
    plain = scene_to_plain(read.scene)
    (work / "scene.pkl").write_bytes(pickle.dumps({"scene": plain, "area": area, "diagonal": diagonal,
                                                 "stats": dataclasses.asdict(stats)}))
    triangles = sum(int(((s["patch_corners"][:, 3] >= 0) + 1).sum()) for s in plain["surfaces"])
    textured = any((s["reflectance_texture"] >= 0).any() or (s["emission_texture"] >= 0).any() for s in plain["surfaces"])
    return {"objects": len(plain["surfaces"]), "triangles": triangles, "area": area, "diagonal": diagonal,
            "textured": bool(textured), "read_seconds": seconds, "lamps": len(plain["lamps"]),
            "notes": list(read.notes)[:20], "skipped": list(read.skipped)}


def _inside_charts(surface, uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """(height, width) texels whose whole square lies on the surface's charts: all four of its
    corners fall on a triangle (the corners are the texel centres of a grid shifted by half a texel)."""
    from dataclasses import replace

    from radiosity_addon.lightmaps.atlas import cover_texels

    shifted = (uv * [width, height] + 0.5) / [width + 1, height + 1]
    corners = np.zeros((height + 1) * (width + 1), dtype=bool)
    corners[cover_texels(replace(surface, lightmap_uv=shifted, lightmap_size=(width + 1, height + 1))).texel] = True
    corners = corners.reshape(height + 1, width + 1)
    return corners[:-1, :-1] & corners[:-1, 1:] & corners[1:, :-1] & corners[1:, 1:]


def _scores(ours: np.ndarray, a: np.ndarray, b: np.ndarray) -> dict:
    from bench.truth import metrics

    if not len(ours):
        return {"texels": 0, "mean_ratio": float("nan"), "rel_rmse": float("nan"), "rel_floor": float("nan")}
    truth = 0.5 * (a + b)
    sigma = float(np.sqrt(np.mean((a - b) ** 2) / 2.0))  # RMS noise of one Cycles bake
    m = metrics(ours, truth, np.ones(len(ours)), floor=sigma / np.sqrt(2.0))
    m["mean_ratio"] = float((ours @ LUMINANCE).mean() / (truth @ LUMINANCE).mean())
    return m


def _black_back_sides() -> None:
    """Every material of the Cycles scene reflects on its front side only (its back side absorbs),
    as the engine's light transport does: the diagnostic one-sided bake."""
    for material in bpy.data.materials:
        tree = material.node_tree
        out = next(node for node in tree.nodes if node.type == "OUTPUT_MATERIAL")
        shader = out.inputs["Surface"].links[0].from_socket
        geometry, mix, black = (tree.nodes.new(kind) for kind in ("ShaderNodeNewGeometry", "ShaderNodeMixShader", "ShaderNodeBsdfDiffuse"))
        black.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        tree.links.new(geometry.outputs["Backfacing"], mix.inputs[0])
        tree.links.new(shader, mix.inputs[1])
        tree.links.new(black.outputs["BSDF"], mix.inputs[2])
        tree.links.new(mix.outputs["Shader"], out.inputs["Surface"])


def stage_cycles(work: Path, key: str, flat: bool, samples: int) -> dict:
    """Cycles' Diffuse bake of the scene as the engine bakes it into our lightmap's texels, scored."""
    from dataclasses import replace

    from bench.cycles_ref import SENTINEL, CyclesBaker
    from radiosity_addon.lightmaps.receivers import texel_receivers
    from radiosity_addon.preparation.prepare import prepare

    saved = pickle.loads((work / "scene.pkl").read_bytes())
    scene = scene_from_plain(saved["scene"])
    if flat:
        scene = flattened(scene)
    ours = pickle.loads((work / f"bake_{key.lower()}{'_flat' if flat else ''}.pkl").read_bytes())["lightmaps"]
    prepared = prepare(scene)[0]
    maps, texel_sets, inside = [], [], []
    for index, (surface, order, lm) in enumerate(zip(prepared.scene.surfaces, prepared.order, ours)):
        width, height, pixels, uv = lm
        uv_here = np.take_along_axis(uv, order[:, :, None], axis=1)  # back into the prepared corner order
        maps.append(SimpleNamespace(width=width, height=height, uv=uv_here))
        texel_sets.append(texel_receivers(replace(surface, lightmap_uv=uv_here, lightmap_size=(width, height)), index))
        inside.append(_inside_charts(surface, uv_here, width, height))
    baker = CyclesBaker(prepared.scene, maps)
    baker.bake(1, seed=0)  # kernels and caches
    first, seconds_a = baker.bake(samples, seed=1)
    second, seconds_b = baker.bake(samples, seed=2)
    direct, seconds_d = baker.bake(max(samples // 4, 4), seed=3, passes=("DIRECT",))
    _black_back_sides()
    one_sided, _ = baker.bake(max(samples // 4, 4), seed=4)
    rows = {"ours": [], "a": [], "b": [], "direct": [], "inner": [], "one_sided": []}
    for (_, _, pixels, _), r, a, b, dl, whole, one in zip(ours, texel_sets, first, second, direct, inside, one_sided):
        # Texels Cycles baked itself in both bakes (and the direct one), not emitting.
        baked = ((a > SENTINEL / 2).all(axis=2) & (b > SENTINEL / 2).all(axis=2) & (dl > SENTINEL / 2).all(axis=2)
                 & (one > SENTINEL / 2).all(axis=2))
        keep = baked.reshape(-1)[r.texel] & (r.emission.max(axis=1) <= 0)
        texel = r.texel[keep]
        rows["inner"].append(whole.reshape(-1)[texel])
        rows["ours"].append(pixels.reshape(-1, 4)[texel, :3].astype(np.float64))
        for name, image in (("a", a), ("b", b), ("direct", dl), ("one_sided", one)):
            rows[name].append(image.reshape(-1, 3)[texel])
    ours_v, a, b, dl, inner, one = (np.concatenate(rows[k]) for k in ("ours", "a", "b", "direct", "inner", "one_sided"))
    light = 0.5 * (a + b) @ LUMINANCE
    bounce = (dl @ LUMINANCE) < BOUNCE_ONLY * light
    scene_mean = float(0.5 * (a[inner] + b[inner]).mean()) if inner.any() else float("nan")
    return {"preset": key, "samples": samples, "flattened_textures": flat, "cycles_seconds": 0.5 * (seconds_a + seconds_b),
            "direct_seconds": seconds_d, "texels_ours": int(sum(len(r.texel) for r in texel_sets)),
            "all": _scores(ours_v[inner], a[inner], b[inner]),
            "bounce_only": dict(_scores(ours_v[inner & bounce], a[inner & bounce], b[inner & bounce]), scene_mean=scene_mean),
            "with_borders": _scores(ours_v, a, b), "with_borders_bounce_only": _scores(ours_v[bounce], a[bounce], b[bounce]),
            # Diagnostic: Cycles with every back side absorbing (the engine reflects light off front sides only).
            "one_sided_over_two_sided": float((one[inner] @ LUMINANCE).mean() / (0.5 * (a[inner] + b[inner]) @ LUMINANCE).mean())
            if inner.any() else float("nan"),
            "one_sided_over_two_sided_bounce_only": float((one[inner & bounce] @ LUMINANCE).mean()
                                                          / (0.5 * (a[inner & bounce] + b[inner & bounce]) @ LUMINANCE).mean())
            if (inner & bounce).any() else float("nan")}


def _render(scene, path: Path, samples: int, exposure: float, baked: bool) -> None:
    scene.render.resolution_x, scene.render.resolution_y = 640, 400
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.exposure = exposure
    if baked:
        from scripts.bake_worker import render

        render(scene, str(path), samples)  # Cycles, emission-only view of the bake
        return
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = True  # what an artist looks at; falls back to the noisy image without OIDN
    scene.cycles.denoiser = "OPENIMAGEDENOISE"
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


def stage_picture(work: Path, key: str, out: Path, samples: int) -> dict:
    """Cycles' render of the original scene, then our bake at `key` written into it by the extension
    and rendered from the same camera; the two side by side in `out` (ours left)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg

    bpy.ops.wm.open_mainfile(filepath=str(work / "asset.blend"))
    setting = SETUPS.get(work.name, SETUPS["helmet"])
    scene = bpy.context.scene
    start = time.perf_counter()
    _render(scene, work / "cycles.png", samples, setting["exposure"], baked=False)
    cycles_seconds = time.perf_counter() - start
    _, scene_io, result_io = _extension()
    read = scene_io.read_scene(bpy.context)
    lightmaps = pickle.loads((work / f"bake_{key.lower()}.pkl").read_bytes())["lightmaps"]
    result = SimpleNamespace(lightmaps=[SimpleNamespace(width=w, height=h, pixels=p, uv=uv) for w, h, p, uv in lightmaps])
    result_io.write_result(scene, read, result)
    scene.radiosity.view = "BAKED"
    _render(scene, work / "ours.png", 16, setting["exposure"], baked=True)
    left, right = mpimg.imread(str(work / "ours.png")), mpimg.imread(str(work / "cycles.png"))
    gap = np.ones((left.shape[0], 8, left.shape[2]), dtype=left.dtype)
    mpimg.imsave(str(out), np.concatenate([left, gap, right], axis=1))
    return {"cycles_render_seconds": cycles_seconds, "cycles_samples": samples, "left": "ours (baked view)",
            "right": f"Cycles path tracing, {samples} spp, denoised"}
