"""What reading the evaluated scene costs beside the bake: `read_scene` (depsgraph walk, mesh arrays,
materials, shared layouts) against the engine's bake of the same scene, as a ratio within one run.

A floor under a sun with N particle copies of a small cube (lighting only: each copy is read, merged
into one surface) and N/10 collection instances of a bevelled box (each baked into its own
rectangle). Medians of 3 reads; one engine bake per N (its time is the denominator).

    .venv/bin/python -m bench.scene_read_bench [--counts 100 1000] [--spacing 0.3]

writes bench/results/scene_read_bench.json, stamped.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

from bench import results
from bench.results import RESULTS


def build(count: int) -> None:
    import bpy

    from scripts.demo_scene import clear_scene, principled_material, quad_object

    clear_scene()
    white = principled_material("White", (0.8, 0.8, 0.8))
    quad_object("Floor", [(-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0)], white)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    bpy.context.scene.collection.objects.link(sun)
    bpy.ops.mesh.primitive_cube_add(size=0.1, location=(0, 0, -10))
    grain = bpy.context.object
    grain.data.materials.append(white)
    bpy.ops.mesh.primitive_plane_add(size=8, location=(0, 0, 0.01))
    emitter = bpy.context.object
    emitter.data.materials.append(white)
    emitter.modifiers.new("Grains", "PARTICLE_SYSTEM")
    settings = emitter.particle_systems[0].settings
    settings.type, settings.count, settings.hair_length = "HAIR", count, 0.05
    settings.render_type, settings.instance_object = "OBJECT", grain
    settings.particle_size = 1.0
    props = bpy.data.collections.new("Props")
    bpy.ops.mesh.primitive_cube_add(size=0.3)
    box = bpy.context.object
    box.modifiers.new("Bevel", "BEVEL").width = 0.03
    box.data.materials.append(white)
    bpy.context.scene.collection.objects.unlink(box)
    props.objects.link(box)
    side = max(1, int(round((count / 10) ** 0.5)))
    for i in range(side * side):
        empty = bpy.data.objects.new(f"Props {i}", None)
        empty.instance_type, empty.instance_collection = "COLLECTION", props
        empty.location = (-4 + 8 * (i % side) / side, -4 + 8 * (i // side) / side, 0.15)
        bpy.context.scene.collection.objects.link(empty)
    bpy.context.view_layer.update()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--counts", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--spacing", type=float, default=0.3)
    args = parser.parse_args()
    import bpy

    from scripts import bake_worker

    bpy.ops.wm.read_homefile(use_empty=True)
    extension = bake_worker.load_extension()
    from radiosity_addon.bake import bake
    from radiosity_addon.settings import BakeSettings

    rows = []
    for count in args.counts:
        build(count)
        settings = BakeSettings(spacing=args.spacing, threshold=1e-2)
        times = []
        for _ in range(3):
            start = time.perf_counter()
            read = extension.operators.scene_io.read_scene(bpy.context, settings)
            times.append(time.perf_counter() - start)
        start = time.perf_counter()
        result = bake(read.scene, settings)
        engine = time.perf_counter() - start
        row = dict(particle_copies=count, collection_copies=len(read.lit) - 3, surfaces=len(read.scene.surfaces),
                   read_seconds=statistics.median(times), engine_seconds=engine,
                   read_share=statistics.median(times) / (statistics.median(times) + engine),
                   elements=result.report.vpl_count)
        print(json.dumps(row))
        rows.append(row)
        out = RESULTS / "scene_read_bench.json"  # after each row: a long run keeps what it measured
        results.write(out, {"spacing": args.spacing, "rows": rows}, results.command_line(__spec__.name), indent=2)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
