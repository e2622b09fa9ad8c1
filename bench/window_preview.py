"""The live preview in a real Blender window: what the viewport draws while the Bake button runs,
how long the main thread stalls when the bake ends, and how the last preview's colours compare with
the finished bake's.

It runs inside Blender with a window (not the bpy module: there the draw handler never runs), here
Debian 13's Blender 4.3 under Xvfb with mesa's software GL, in the chroot bench/window_chroot.sh
builds (the repository bind-mounted at /repo):

    bash bench/window_chroot.sh
    chroot /work/chroot-trixie xvfb-run -a -s "-screen 0 1600x1000x24" \\
        blender --factory-startup -p 0 0 1600 1000 --python /repo/bench/window_preview.py -- [options]

Options (after `--`): `--scenes demo furniture`, `--views AgX Standard` (the scene's view transform
for each bake), `--extension DIR` (load the add-on from another checkout, to measure an older
commit; its commit is stored), `--out FILE` (default bench/results/window_preview.json), `--docs`
(save the furnished blockout's three preview screenshots to docs/preview_1.png .. preview_3.png),
`--shots DIR` (every screenshot, default /tmp/window_preview), `--shading` (the viewport's shading,
default MATERIAL), `--exposure` (the scene's exposure for every bake, default 0).

Each scene (preview_bench.build_scene: the demo at the default preset, the furnished blockout at
about 100,000 texels) is baked once per view transform in the 3D viewport, set to Material Preview
(`--shading`) through the scene camera with the sidebar's Radiosity tab open, by the Bake operator invoked with
the viewport's context, as the button does. Measured, from a draw handler drawn after the
preview's own and a 10 ms timer:
- `frames_drawn`: preview frames the viewport drew (a frame counts once, when first drawn);
- `first_drawn`: seconds from the click to the first preview drawn;
- `longest_gap`: the longest wait between drawn previews, the finished light counting as the last
  (the finished lightmaps drawn as a preview where the operator does so, else the first drawing
  after the bake ended);
- `bake_seconds`: from the click to the operator's writing of the result; `held_seconds`: how long
  the operator kept a preview (the finished lightmaps, where it draws them) over the written
  result after that (negative: it ended before writing);
- `end_stall`: the main thread's longest stall from the writing of the result to 3 s after the
  operator ended (timer ticks' gaps past their 10 ms), and `running_stall`, the longest before;
- `shader_compile`: seconds after the end during which Blender reported a shader compilation job
  (Blender 4.3.2 never did, even while its viewport said "Compiling shaders");
- colour (`colour_last`, `colour_baked`): after the bake, a preview frame is shown again over the
  finished materials and the window captured, then without it (the finished bake, once no shader
  compiles): the difference in 8-bit display code values at points on the surfaces the camera sees
  (each face's centre and points towards its corners, 5x5-pixel means; the median and 90th
  percentile over them, which leave out the few on edges), and per object. `colour_last` shows
  the last preview frame drawn during the bake (its light may still lag the final one); `colour_baked` shows the
  finished lightmaps as a preview frame, the same light as the baked materials: what is left there
  is how the two are drawn (colour management, and the material's specular, which the preview
  leaves out).
- `stalls` (every tick gap over 0.25 s, seconds after the click and length) and `longest_draw`
  (the longest viewport drawing, PRE_VIEW to POST_VIEW handler);
- `after_end_vs_finished`: screenshots AFTER_END seconds after the operator ended, each against
  the finished picture (median |difference| over the colour points): a grey picture while
  shaders compile shows as a large difference;
- `finish_seconds`: the operator's writing of the result (its `_finish`), and
  `first_draw_after_finish`: the viewport's first drawing after it (the new materials' first).
EEVEE's viewport samples are set to 1: on software GL each sample is a redraw of a second or more,
which would otherwise fill every gap measured.
Screenshots are of the X screen (`import -window root`), cropped to the 3D viewport and its sidebar.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import bpy

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench import results  # noqa: E402
from bench.preview_bench import build_scene  # noqa: E402

TICK = 0.01
PATCH = 2  # pixels each side of a sample point: 5x5 means
STALL_AFTER_END = 3.0
AFTER_END = (0.0, 0.3, 0.6, 1.2)  # screenshots this long after the main thread is free again at the end


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="window_preview", description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", nargs="+", default=["demo", "furniture"])
    parser.add_argument("--views", nargs="+", default=["AgX", "Standard"])
    parser.add_argument("--extension", default=str(REPO))
    parser.add_argument("--out", default=str(results.RESULTS / "window_preview.json"))
    parser.add_argument("--docs", action="store_true")
    parser.add_argument("--shots", default="/tmp/window_preview")
    parser.add_argument("--shading", default="MATERIAL", choices=["SOLID", "MATERIAL", "RENDERED"])
    parser.add_argument("--exposure", type=float, default=0.0, help="the scene's exposure for every bake")
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    return parser.parse_args(argv)


def load(path: str):
    """The add-on package from the checkout at `path`, registered."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("radiosity_baker", Path(path) / "__init__.py",
                                                  submodule_search_locations=[path])
    module = importlib.util.module_from_spec(spec)
    sys.modules["radiosity_baker"] = module
    spec.loader.exec_module(module)
    module.register()
    return module


def viewport():
    """(window, area, region) of the first 3D viewport."""
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    return window, area, next(r for r in area.regions if r.type == "WINDOW")


class Watch:
    """A 10 ms timer's ticks and a draw handler's record of the preview frames drawn."""

    def __init__(self, preview) -> None:
        self.preview = preview
        self.ticks: list[tuple[float, bool, bool]] = []  # (time, a bake running, a shader compiling)
        self.drawn: dict[int, float] = {}  # frame number: first drawn
        self.phases: dict[int, str] = {}  # frame number: its phase
        self.draws: list[tuple[float, int | None]] = []
        self.began: list[float] = []  # each viewport drawing's start (its PRE_VIEW)
        self.handles = [bpy.types.SpaceView3D.draw_handler_add(self.begin, (), "WINDOW", "PRE_VIEW"),
                        bpy.types.SpaceView3D.draw_handler_add(self.draw, (), "WINDOW", "POST_VIEW")]
        bpy.app.timers.register(self.tick, first_interval=TICK, persistent=True)
        self.bakes = None

    def tick(self):
        running = self.bakes is not None and self.bakes.running is not None
        self.ticks.append((time.perf_counter(), running, bpy.app.is_job_running("SHADER_COMPILATION")))
        return TICK

    def begin(self) -> None:
        self.began.append(time.perf_counter())

    def draw(self) -> None:
        now = time.perf_counter()
        number = self.preview._gpu.get("number") if self.preview.current() is not None else None
        self.draws.append((now, number))
        if number is not None and number not in self.drawn:
            self.drawn[number] = now
            self.phases[number] = self.preview.current().phase

    def reset(self) -> None:
        self.ticks.clear()
        self.drawn.clear()
        self.phases.clear()
        self.draws.clear()
        self.began.clear()


def screenshot(path: Path, window, area) -> subprocess.Popen:
    """Capture the X screen cropped to the area (viewport and sidebar), without waiting."""
    top = window.height - (area.y + area.height)
    crop = f"{area.width}x{area.height}+{area.x}+{top}"
    path.parent.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(["import", "-window", "root", "-crop", crop, "+repage", str(path)])


def pixels(path: Path):
    """A screenshot's 8-bit RGB, rows from the top, (height, width, 3)."""
    import numpy as np

    size = subprocess.run(["identify", "-format", "%w %h", str(path)], capture_output=True, text=True, check=True)
    width, height = map(int, size.stdout.split())
    raw = subprocess.run(["convert", str(path), "-depth", "8", "rgb:-"], capture_output=True, check=True).stdout
    return np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 3).astype(float)


def click(window, x: float, y: float) -> None:
    """A left click at window coordinates (from the bottom left), through the X server."""
    subprocess.run(["xdotool", "mousemove", str(int(window.x + x)), str(int(window.height - y)), "click", "1"],
                   check=False)


def open_sidebar_tab(window, area, name: str = "Radiosity"):
    """Open the viewport's sidebar and click down its tab column until `name` is the active tab."""
    area.spaces.active.show_region_ui = True
    yield 0.5
    sidebar = next(r for r in area.regions if r.type == "UI")
    for step in range(24):
        if sidebar.active_panel_category == name:
            return
        click(window, sidebar.x + sidebar.width - 8, sidebar.y + sidebar.height - 20 - 16 * step)
        yield 0.3
    print(f"window_preview: the sidebar's {name} tab was not found; it shows {sidebar.active_panel_category}")


def sample_points(scene, area, region) -> dict[str, list[tuple[int, int]]]:
    """Viewport points to compare colours at, in the area's screenshot (from its top left), by object:
    on each face of each mesh, its centre and the points 60% of the way from it to each corner, where
    they fall inside the camera's frame and the camera sees them (a ray from it hits them first)."""
    from bpy_extras.view3d_utils import location_3d_to_region_2d

    rv3d = area.spaces.active.region_3d
    camera = scene.camera
    depsgraph = bpy.context.evaluated_depsgraph_get()
    frame = [location_3d_to_region_2d(region, rv3d, camera.matrix_world @ corner)
             for corner in camera.data.view_frame(scene=scene)]
    low = (min(p.x for p in frame) + 4, min(p.y for p in frame) + 4)
    high = (max(p.x for p in frame) - 4, max(p.y for p in frame) - 4)
    eye = camera.matrix_world.translation
    points: dict[str, list[tuple[int, int]]] = {}
    for obj in scene.objects:
        if obj.type != "MESH":
            continue
        world = obj.matrix_world
        for polygon in obj.data.polygons:
            centre = world @ polygon.center
            for place in [centre] + [centre + 0.6 * (world @ obj.data.vertices[i].co - centre) for i in polygon.vertices]:
                at = location_3d_to_region_2d(region, rv3d, place)
                if at is None or not (low[0] < at.x < high[0] and low[1] < at.y < high[1]):
                    continue
                hit, location, _, _, hit_object, _ = scene.ray_cast(depsgraph, eye, (place - eye).normalized())
                if hit and hit_object.name == obj.name and (location - place).length < 1e-3 * (place - eye).length:
                    points.setdefault(obj.name, []).append(
                        (int(region.x - area.x + at.x), int(area.y + area.height - (region.y + at.y))))
    return points


def colour_difference(over: Path, final: Path, points: dict) -> dict:
    """The preview shown over the finished bake against the finished bake alone, in 8-bit code
    values at each point (5x5 means): per point its largest channel's |difference| and its mean
    signed difference; over every point the median and 90th percentile of the first, the mean of
    the second; per object the median point's colours."""
    import numpy as np

    a, b = pixels(over), pixels(final)

    def patch(image, x, y):
        return image[y - PATCH:y + PATCH + 1, x - PATCH:x + PATCH + 1].reshape(-1, 3).mean(axis=0)

    every, objects = [], {}
    for name, places in points.items():
        rows = [(patch(a, x, y), patch(b, x, y)) for x, y in places]
        largest = [float(np.abs(pa - pb).max()) for pa, pb in rows]
        every += [(big, float((pa - pb).mean())) for big, (pa, pb) in zip(largest, rows)]
        middle = rows[int(np.argsort(largest)[len(largest) // 2])]
        objects[name] = {"points": len(rows), "median_largest": round(statistics.median(largest), 1),
                         "preview": [round(float(v), 1) for v in middle[0]],
                         "final": [round(float(v), 1) for v in middle[1]]}
    largest = [big for big, _ in every]
    return {"points": len(every), "median": round(statistics.median(largest), 1),
            "p90": round(float(np.percentile(largest, 90)), 1),
            "signed_mean": round(statistics.fmean(signed for _, signed in every), 2), "objects": objects}


def timings(watch: Watch, clicked: float) -> dict:
    """The frames drawn, the waits between them and the main thread's stalls (see the docstring)."""
    ticks = watch.ticks
    running = [i for i, (_, run, _) in enumerate(ticks) if run]
    end = ticks[running[-1]][0]  # the operator's last tick
    written, writing = watch.finishes[-1]  # when it began writing the result, and for how long
    gaps = [(ticks[i][0], ticks[i + 1][0] - ticks[i][0] - TICK) for i in range(len(ticks) - 1)]
    drawn = sorted(watch.drawn.values())
    finished = next((t for t, number in watch.draws if t > end and number is None), None)
    compiling = [t for t, run, busy in ticks if t > end and busy]
    # the finished light: the finished lightmaps drawn as a preview, else the baked materials' first picture
    shown_finished = any(phase == "Finished" for phase in watch.phases.values())
    waits = [b - a for a, b in zip(drawn, drawn[1:] + ([finished] if finished and not shown_finished else []))]
    return {
        "frames_drawn": len(drawn),
        "first_drawn": round(drawn[0] - clicked, 3) if drawn else None,
        "longest_gap": round(max(waits), 3) if waits else None,
        "bake_seconds": round(written - clicked, 3),
        "held_seconds": round(end - written - writing, 3),
        "click_stall": round(max([ticks[0][0] - clicked - TICK] + [g for t, g in gaps if t <= clicked + 0.5]), 3),
        "running_stall": round(max((g for t, g in gaps if clicked + 0.5 < t and t + g + TICK < written), default=0.0), 3),
        "end_stall": round(max(g for t, g in gaps if t + g + TICK >= written and t <= end + STALL_AFTER_END), 3),
        "finished_drawn_after_end": round(finished - end, 3) if finished else None,
        "shader_compile": round(compiling[-1] - end, 3) if compiling else 0.0,
        "drawn_at": [round(t - clicked, 3) for t in drawn],
        "stalls": [[round(t - clicked, 3), round(g, 3)] for t, g in gaps if g > 0.25],
        "longest_draw": round(max((b - a for a, (b, _) in zip(watch.began, watch.draws) if b >= a), default=0.0), 3),
    }


def timed_finish(bake_module, finishes: list):
    """Time the Bake operator's `_finish` (writing the result into the file) each time it runs."""
    finish = bake_module._finish

    def timed(*args, **kwargs):
        began = time.perf_counter()
        try:
            return finish(*args, **kwargs)
        finally:
            finishes.append((began, time.perf_counter() - began))

    bake_module._finish = timed


def one_bake(extension, watch: Watch, scene_name: str, view: str, shots: Path, measured: dict):
    """Bake the scene once from the viewport, screenshots early, mid-bake and finished; then the last
    preview over the finished bake and the finished bake alone. Fills `measured`."""
    preview, bakes = extension.operators.preview, extension.operators.bake.bakes
    window, area, region = viewport()
    scene = bpy.context.scene
    scene.view_settings.view_transform = view
    scene.eevee.taa_samples = 1  # one viewport sample: on software GL each one is a redraw of seconds
    yield 1.0
    prefix = shots / f"{scene_name}_{view.replace(' ', '_')}"
    pending, last, taken = [], None, set()
    watch.reset()
    clicked = time.perf_counter()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.radiosity.bake("INVOKE_DEFAULT")
    job = bakes.last
    while bakes.running is not None:
        shown = preview.current()
        if shown is not None and shown.phase != "Finished":  # the bake's own previews, not the finished one
            last = shown
        if watch.drawn and "early" not in taken:
            taken.add("early")
            pending.append(screenshot(Path(f"{prefix}_1_early.png"), window, area))
        progress = job.latest
        if progress is not None and progress.fraction >= 0.5 and len(watch.drawn) >= 2 and "mid" not in taken:
            taken.add("mid")
            pending.append(screenshot(Path(f"{prefix}_2_mid.png"), window, area))
        yield 0.05
    began = time.perf_counter()
    for number, after in enumerate(AFTER_END):  # the first pictures after the end: a grey shader-compile flash?
        yield max(0.0, began + after - time.perf_counter())
        pending.append(screenshot(Path(f"{prefix}_after_{number}.png"), window, area))
    while time.perf_counter() - began < 2.0 or bpy.app.is_job_running("SHADER_COMPILATION"):
        yield 0.1
    yield 0.5
    pending.append(screenshot(Path(f"{prefix}_3_finished.png"), window, area))
    measured.update(timings(watch, clicked))
    finished_at, measured["finish_seconds"] = watch.finishes[-1]
    measured["written_after_click"] = round(finished_at - clicked, 3)
    after = [(a, b) for a, (b, _) in zip(watch.began, watch.draws) if a > finished_at]
    measured["first_draw_after_finish"] = round(after[0][1] - after[0][0], 3) if after else None
    measured["finish_seconds"] = round(measured["finish_seconds"], 3)
    measured["texels"], measured["points"] = job.result.report.texel_count, job.result.report.vpl_count
    # the finished lightmaps as a preview frame: the same light as the baked materials', drawn the preview's way
    baked = preview.make_frame(preview.Surfaces.of(job.read.scene, job.settings.store), job.result.lightmaps,
                               "finished", 10 ** 6)
    for name, frame in (("last", last), ("baked", baked)):
        if frame is None:
            continue
        if hasattr(preview, "prepare"):
            preview.prepare(scene)
        preview.show(frame)
        yield 1.0
        pending.append(screenshot(Path(f"{prefix}_4_{name}_over.png"), window, area))
        yield 0.5
        preview.clear()
        yield 1.0
        pending.append(screenshot(Path(f"{prefix}_5_{name}_final.png"), window, area))
        for process in pending:
            process.wait()
        measured[f"colour_{name}"] = colour_difference(Path(f"{prefix}_4_{name}_over.png"),
                                                       Path(f"{prefix}_5_{name}_final.png"), sample_points(scene, area, region))
    for process in pending:
        process.wait()
    points = sample_points(scene, area, region)
    measured["after_end_vs_finished"] = [  # median |difference| of each picture after the end from the finished one
        [after, colour_difference(Path(f"{prefix}_after_{number}.png"), Path(f"{prefix}_3_finished.png"),
                                  points)["median"]] for number, after in enumerate(AFTER_END)]
    print(f"window_preview: {scene_name} {view}: " + ", ".join(
        f"{k} {v}" for k, v in measured.items() if not k.startswith("colour") and k != "drawn_at"), flush=True)
    for name in ("last", "baked"):
        colour = measured.get(f"colour_{name}")
        if colour:
            print(f"window_preview:   {name} preview - final at {colour['points']} points: median {colour['median']}, "
                  f"p90 {colour['p90']}, signed mean {colour['signed_mean']}; " + ", ".join(
                      f"{k} {p['preview']} vs {p['final']}" for k, p in colour["objects"].items()), flush=True)


def docs_pictures(shots: Path) -> list[str]:
    """The furnished blockout's three screenshots under AgX into docs/, at 60% of their size."""
    names = []
    for number, moment in ((1, "early"), (2, "mid"), (3, "finished")):
        source = shots / f"furniture_AgX_{number}_{moment}.png"
        target = results.DOCS / f"preview_{number}.png"
        subprocess.run(["convert", str(source), "-resize", "60%", "-strip", "-define", "png:compression-level=9",
                        "-define", "png:compression-filter=5", str(target)], check=True)
        names.append(str(target))
    return names


def run(args: argparse.Namespace):
    import gpu

    extension = load(args.extension)
    watch = Watch(extension.operators.preview)
    watch.bakes = extension.operators.bake.bakes
    watch.finishes = []
    timed_finish(extension.operators.bake, watch.finishes)
    yield 1.0
    window, area, region = viewport()
    subprocess.run(["xdotool", "mousemove", str(window.width // 2), str(window.height // 2), "key", "Escape"],
                   check=False)  # the splash screen
    yield 0.5
    space = area.spaces.active
    space.shading.type = args.shading
    overlay = space.overlay  # no grid, axes, cursor or lamp outlines over the pictures compared
    for name in ("show_floor", "show_axis_x", "show_axis_y", "show_cursor", "show_extras"):
        setattr(overlay, name, False)
    yield from open_sidebar_tab(window, area)
    scenes = {}
    for scene_name in args.scenes:
        for view in args.views:
            with bpy.context.temp_override(window=window, area=area, region=region):
                bpy.ops.radiosity.clear()  # the sidebar's Last Bake empty again
            build_scene(scene_name)
            bpy.context.scene.view_settings.exposure = args.exposure
            space.region_3d.view_perspective = "CAMERA"
            measured = scenes.setdefault(scene_name, {}).setdefault(view, {})
            yield from one_bake(extension, watch, scene_name, view, Path(args.shots), measured)
    pictures = docs_pictures(Path(args.shots)) if args.docs else []
    commit = subprocess.run(["git", "-C", args.extension, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    data = {"blender": bpy.app.version_string, "gpu": f"{gpu.platform.backend_type_get()} {gpu.platform.renderer_get()}",
            "extension_commit": commit, "shading": f"{args.shading}, scene camera", "exposure": args.exposure,
            "scenes": scenes}
    command = "blender --factory-startup -p 0 0 1600 1000 --python bench/window_preview.py -- " + " ".join(
        sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
    results.write(Path(args.out), data, command.strip(), pictures=pictures, indent=1)
    print(f"window_preview: wrote {args.out}", flush=True)


def main() -> None:
    args = arguments()
    steps = run(args)

    def step():
        try:
            return next(steps)
        except StopIteration:
            bpy.ops.wm.quit_blender()
        except Exception:  # noqa: BLE001 - a failed bench must still end Blender
            import traceback

            traceback.print_exc()
            sys.stdout.flush()
            os._exit(1)
        return None

    bpy.app.timers.register(step, first_interval=1.0)


if __name__ == "__main__":
    main()
