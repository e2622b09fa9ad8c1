"""Builds the fuzz suite's input files, in a process of its own: python -m tests.cli.scenes FOLDER

box.blend          the demo box (8 objects, an emitter), saved uncompressed
textured/          scene.blend: a floor whose material reads //wood.png (relative, not packed), lit by a
                   lamp linked from //lib/lamps.blend; wood.png; lib/lamps.blend
dark.blend         a floor and no light
nan.blend          the box plus an object with a NaN vertex
inf.blend          the box plus an object with an infinite vertex
zero_area.blend    the box plus an object whose only face has no area
exr.blend          the box with the panel's Save EXR on
"""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import bpy

from scripts.bake_worker import load_extension, release_extension
from scripts.demo_scene import build_demo_scene, clear_scene, mesh_object, principled_material, quad_object


def save(path: Path) -> None:
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=False, relative_remap=True)


def box(path: Path, extra=None) -> None:
    bpy.ops.wm.read_homefile(use_empty=True)
    build_demo_scene()
    if extra is not None:
        extra()
    save(path)


def textured(folder: Path) -> None:
    (folder / "lib").mkdir(parents=True)
    bpy.ops.wm.read_homefile(use_empty=True)
    light = bpy.data.lights.new("Linked Lamp", "POINT")
    light.energy = 300.0
    lamp = bpy.data.objects.new("Linked Lamp", light)
    lamp.location = (0.0, 0.0, 1.5)
    bpy.context.scene.collection.objects.link(lamp)
    save(folder / "lib" / "lamps.blend")

    bpy.ops.wm.read_homefile(use_empty=True)
    clear_scene()
    image = bpy.data.images.new("wood", 16, 16)
    image.pixels.foreach_set([0.6, 0.4, 0.2, 1.0] * 256)
    image.filepath_raw = str(folder / "wood.png")
    image.file_format = "PNG"
    image.save()
    wood = principled_material("Wood", (0.5, 0.5, 0.5))
    tree = wood.node_tree
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    tree.links.new(texture.outputs["Color"], tree.nodes["Principled BSDF"].inputs["Base Color"])
    floor = quad_object("Floor", [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], wood)
    floor.data.uv_layers.new(name="UVMap")
    save(folder / "scene.blend")  # saved once, so the paths below can be relative to it
    image.filepath = "//wood.png"
    with bpy.data.libraries.load(str(folder / "lib" / "lamps.blend"), link=True, relative=True) as (_, target):
        target.objects = ["Linked Lamp"]
    bpy.context.scene.collection.objects.link(target.objects[0])
    save(folder / "scene.blend")
    (folder / "scene.blend1").unlink()  # the second save's backup


def dark(path: Path) -> None:
    bpy.ops.wm.read_homefile(use_empty=True)
    clear_scene()
    quad_object("Floor", [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], principled_material("Grey", (0.5,) * 3))
    save(path)


def odd_vertex(value: float):
    def add() -> None:
        mesh_object("Odd Vertex", [(0, 0, 0.5), (0.3, 0, 0.5), (0.3, value, 0.5)], [(0, 1, 2)],
                    principled_material("Odd", (0.5,) * 3))
    return add


def zero_area() -> None:
    mesh_object("Flat Sliver", [(0, 0, 0.5), (0.5, 0, 0.5), (1.0, 0, 0.5)], [(0, 1, 2)],
                principled_material("Sliver", (0.5,) * 3))


def smooth_ball() -> None:
    """A smooth-shaded ball in the box: its texels are lit apart from the solve (two-level)."""
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.4, location=(0.3, 0.3, 0.4))
    bpy.ops.object.shade_smooth()
    bpy.context.object.data.materials.append(principled_material("Ball", (0.7, 0.7, 0.7)))


def save_exr_on(path: Path) -> None:
    """The box with the panel's Save EXR on (the setting exists while the extension is registered)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    build_demo_scene()
    extension = load_extension()
    bpy.context.scene.radiosity.save_exr = True
    save(path)
    extension.unregister()
    release_extension(extension)


if __name__ == "__main__":
    OUT = Path(sys.argv[1])
    OUT.mkdir(parents=True, exist_ok=True)
    box(OUT / "box.blend")
    textured(OUT / "textured")
    dark(OUT / "dark.blend")
    box(OUT / "nan.blend", odd_vertex(math.nan))
    box(OUT / "inf.blend", odd_vertex(math.inf))
    box(OUT / "zero_area.blend", zero_area)
    box(OUT / "smooth.blend", smooth_ball)
    save_exr_on(OUT / "exr.blend")  # last: it registers the extension
    print("scenes in", os.fspath(OUT))
