"""xatlas's hang at an atlas's destruction, and the engine's way round it (radiosity_addon/lightmaps/atlas_worker.py).

    .venv/bin/python -m bench.atlas_hang [--rounds 200] [--out bench/results/atlas_hang.json]

Two arms over the demo scene's meshes (scripts/demo_scene.py, read through the bpy module), each
`--rounds` times over every mesh:
- raw: xatlas as a plain caller uses it, each atlas made and destroyed in one process (a child of
  this one, so a hang can be seen and ended: no atlas for `--stall` seconds counts as one hang, and
  the child is replaced);
- engine: `atlas.parametrize`, one AtlasWorker per round (as one per bake).
It prints each arm's calls, hangs, retries and seconds, and writes them as JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from bench import results
from bench.results import RESULTS

RAW_CHILD = r"""
import pickle, sys, numpy as np, xatlas
meshes = pickle.load(sys.stdin.buffer)
for positions, faces in meshes:
    atlas = xatlas.Atlas()
    atlas.add_mesh(positions, faces)
    options = xatlas.PackOptions(); options.texels_per_unit = 1.0; options.padding = 2; options.bilinear = True
    atlas.generate(xatlas.ChartOptions(), options)
    del atlas  # destroyed here: where xatlas may hang
    sys.stdout.write("."); sys.stdout.flush()
"""


def demo_surfaces():
    """The demo scene's meshes as the engine's surfaces (world space, one patch per face)."""
    import bpy
    import numpy as np

    from radiosity_addon.scene import NO_CORNER, Surface
    from scripts import demo_scene

    demo_scene.build_demo_scene()
    surfaces = []
    for obj in bpy.context.scene.objects:
        if obj.type != "MESH":
            continue
        mesh = obj.data
        positions = np.array([tuple(obj.matrix_world @ v.co) for v in mesh.vertices])
        corners = [list(p.vertices) + [NO_CORNER] * (4 - len(p.vertices)) for p in mesh.polygons]
        surfaces.append(Surface(obj.name, positions, np.array(corners), 0.5, 0.0))
    return surfaces


def raw_arm(surfaces, rounds: int, stall: float, spacing: float) -> dict:
    import pickle

    import numpy as np

    meshes = []
    for surface in surfaces:
        tris, _ = surface.triangles()
        positions = ((surface.positions - surface.positions.mean(axis=0)) / spacing).astype(np.float32)
        meshes.append((positions, tris.astype(np.uint32)))
    left, hangs, began = rounds * len(meshes), 0, time.perf_counter()
    while left:
        child = subprocess.Popen([sys.executable, "-c", RAW_CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        batch = [meshes[i % len(meshes)] for i in range(left)]
        child.stdin.write(pickle.dumps(batch))
        child.stdin.close()
        os.set_blocking(child.stdout.fileno(), False)
        last = time.monotonic()
        while True:
            chunk = child.stdout.read()
            if chunk:
                left -= len(chunk)
                last = time.monotonic()
            elif child.poll() is not None:
                break
            elif time.monotonic() - last > stall:
                hangs += 1
                child.kill()
                child.wait()
                break
            else:
                time.sleep(0.01)
        print(f"raw: {rounds * len(meshes) - left} atlases, {hangs} hangs", flush=True)
        if child.returncode not in (0, -9):
            raise RuntimeError(f"the raw child failed (exit code {child.returncode})")
    return {"atlases": rounds * len(meshes), "hangs": hangs, "seconds": time.perf_counter() - began}


def engine_arm(surfaces, rounds: int, spacing: float) -> dict:
    from radiosity_addon.lightmaps.atlas import parametrize
    from radiosity_addon.lightmaps.atlas_worker import AtlasWorker

    retries, began = 0, time.perf_counter()
    for number in range(rounds):
        with AtlasWorker() as worker:
            for surface in surfaces:
                parametrize(surface, spacing, 2, worker)
            retries += worker.retries
        if (number + 1) % 20 == 0:
            print(f"engine: {number + 1} rounds, {retries} retries", flush=True)
    return {"atlases": rounds * len(surfaces), "hangs": 0, "retries": retries, "seconds": time.perf_counter() - began}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=200)
    parser.add_argument("--stall", type=float, default=20.0, help="seconds without an atlas that count as a hang (raw arm)")
    parser.add_argument("--spacing", type=float, default=0.05, help="texel size, as the demo's bake (scene units)")
    parser.add_argument("--out", type=Path, default=RESULTS / "atlas_hang.json")
    args = parser.parse_args()
    import bpy
    import numpy

    surfaces = demo_surfaces()
    print(f"bpy {bpy.app.version_string}, numpy {numpy.__version__}, {len(surfaces)} meshes, {args.rounds} rounds", flush=True)
    raw = raw_arm(surfaces, args.rounds, args.stall, args.spacing)
    engine = engine_arm(surfaces, args.rounds, args.spacing)
    data = {"bpy": bpy.app.version_string, "numpy": numpy.__version__, "meshes": len(surfaces), "rounds": args.rounds,
            "raw": raw, "engine": engine}
    print(json.dumps(results.write(args.out, data, results.command_line(__spec__.name)), indent=1))


if __name__ == "__main__":
    main()
