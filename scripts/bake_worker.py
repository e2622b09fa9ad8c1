"""The child process of scripts/bake.py: open the file, bake, write the staged outputs, report.

    python scripts/bake_worker.py JOB_FOLDER                          (the bpy module)
    blender -b --python scripts/bake_worker.py -- JOB_FOLDER          (Blender)

JOB_FOLDER/job.json holds the command line (checked already), the input file and the staged outputs
(scripts/staged_outputs.py) to write; every outcome, success or one line of error, goes to
JOB_FOLDER/status.json. Outputs this process plans itself (Save EXR's file, known once the .blend is
open) are named in JOB_FOLDER/worker_outputs.json before anything is made, so the parent can commit
or remove them. The parent keeps this process's stderr, and kills it to cancel.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
import time
import traceback
from pathlib import Path

# Run as a file (by Python, or by Blender's --python, which puts no folder on sys.path at all), this
# script finds its sibling modules (scripts.*) and the engine from the repository's root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from scripts.bake import (
    JOB,
    PROGRESS,
    REPO,
    STATUS,
    WORKER_OUTPUTS,
    Refused,
    _read_json,
    _write_json,
    one_line,
    parse_args,
)
from scripts.staged_outputs import OutputError, OutputSet

EXTENSION_ID = "radiosity_baker"


_registered = []  # the extension package if this script registered it (unregistered before exit)


def load_extension():
    """The extension's package: the installed and enabled one if Blender has it, else the repo's own
    (registered here)."""
    for name, module in list(sys.modules.items()):
        if name.startswith("bl_ext.") and name.endswith("." + EXTENSION_ID):
            return module
    spec = importlib.util.spec_from_file_location(
        EXTENSION_ID, REPO / "__init__.py", submodule_search_locations=[str(REPO)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[EXTENSION_ID] = module
    spec.loader.exec_module(module)
    module.register()
    _registered.append(module)
    return module


def _set(props, name: str, value, option: str) -> None:
    """Write a checked value into the scene's setting and make sure Blender kept it (it clamps)."""
    setattr(props, name, value)
    stored = getattr(props, name)
    if isinstance(value, float) and not math.isclose(stored, value, rel_tol=1e-6, abs_tol=1e-30):
        raise Refused(f"{option} {value:g} is outside what the '{props.label(name)}' setting holds (it became {stored:g})")


def apply_options(props, args: argparse.Namespace, view_layer) -> None:
    if args.quality is not None:
        props.quality = args.quality.upper()
    if args.spacing is not None or args.threshold is not None or args.texel_size is not None:
        if props.quality != "CUSTOM":  # keep the preset's other values
            resolved = props.resolve(view_layer)
            props.spacing, props.threshold, props.resolution = resolved.spacing, resolved.threshold, 1.0 / resolved.texel_size
        props.quality = "CUSTOM"
    if args.spacing is not None:
        _set(props, "spacing", args.spacing, "--spacing")
    if args.texel_size is not None:
        _set(props, "resolution", 1.0 / args.texel_size, "--texel-size")
    if args.threshold is not None:
        _set(props, "threshold", 0.0 if args.threshold == "auto" else args.threshold, "--threshold")
    if args.time_limit is not None:
        _set(props, "time_limit", args.time_limit, "--time-limit")
    if args.cluster is not None:
        props.cluster = args.cluster
    for effect in ("visibility", "colour", "interreflection", "unreachable", "store"):
        if getattr(args, effect, None) is not None:
            setattr(props, effect, getattr(args, effect))


def render(scene, path: str, samples: int) -> None:
    import bpy

    from scripts.demo_scene import default_camera

    temporary = None
    if scene.camera is None:
        temporary = default_camera(scene)
        scene.camera = temporary
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    if scene.cycles.samples != samples:
        raise Refused(f"--samples {samples} is more than this Cycles takes ({scene.cycles.samples} at most)")
    scene.cycles.use_denoising = False
    scene.render.image_settings.file_format = "PNG"
    scene.render.use_file_extension = False
    scene.render.filepath = path
    try:
        bpy.ops.render.render(write_still=True, scene=scene.name)
    finally:
        if temporary is not None:
            scene.camera = None
            bpy.data.objects.remove(temporary, do_unlink=True)
    if not os.path.exists(path) or os.path.getsize(path) == 0:
        raise RuntimeError(f"the render wrote no image for --render {path}")


class ProgressWriter:
    """Keeps the bake's latest progress in a file, in words, for the parent to print (bake.py):
    at most every WRITE_EVERY seconds, and at every new phase."""

    WRITE_EVERY = 0.25

    def __init__(self, path: str, duration) -> None:
        self.path, self.duration = path, duration
        self.written, self.phase = 0.0, ""

    def __call__(self, progress) -> None:
        now = time.monotonic()
        if progress.phase == self.phase and now - self.written < self.WRITE_EVERY and progress.fraction < 1.0:
            return
        self.written, self.phase = now, progress.phase
        left = f", {self.duration(progress.left_now())} left" if progress.seconds_left is not None else ""
        _write_json(self.path, {"phase": progress.phase, "fraction": progress.fraction,
                                "line": f"{progress.phase} {100 * progress.fraction:.0f}%{left}"})


class PreviewWriter:
    """Writes each preview of the bake (--preview-dir) as DIR/NNNN/OBJECT.exr, one float image per
    lightmap, the folder renamed into place once whole; DIR/previews.json lists them (number, phase,
    seconds since the bake began, its scene read included, folder, files) and is replaced whole each time."""

    def __init__(self, folder: str) -> None:
        self.folder, self.started, self.listed = folder, time.perf_counter(), []

    def __call__(self, lightmaps: list, phase: str) -> None:
        import bpy

        number = len(self.listed) + 1
        name = f"{number:04d}"
        part = os.path.join(self.folder, f".{name}.part")
        os.makedirs(part)
        files = []
        for lightmap in (m for m in lightmaps if m is not None):
            file = "".join(c if c.isalnum() or c in "-_." else "_" for c in lightmap.name) + ".exr"
            image = bpy.data.images.new(f"radiosity preview {name}", lightmap.width, lightmap.height, alpha=True,
                                        float_buffer=True)
            try:
                image.pixels.foreach_set(lightmap.pixels.astype("float32").ravel())
                image.filepath_raw = os.path.join(part, file)
                image.file_format = "OPEN_EXR"
                image.save()
            finally:
                bpy.data.images.remove(image)
            files.append(file)
        os.rename(part, os.path.join(self.folder, name))
        self.listed.append({"number": number, "phase": phase, "seconds": round(time.perf_counter() - self.started, 3),
                            "folder": name, "files": files})
        _write_json(os.path.join(self.folder, "previews.json"), {"previews": self.listed})


def estimate(extension, scene, view_layer) -> str:
    """The sidebar's estimate of the bake as set: its points and time on this machine."""
    estimates = extension.radiosity_addon.estimates
    resolved = scene.radiosity.resolve(view_layer)
    counts = estimates.estimate_counts(extension.operators.scene_io.scene_extent(view_layer)[2], resolved.spacing,
                                       resolved.texel_size)
    seconds = extension.operators.properties.throughput().seconds(counts)
    return (f"about {counts.texels or counts.elements:,} texels, {counts.elements:,} points, "
            f"{estimates.duration_range(*seconds)}")


def step(text: str) -> None:
    """Progress on stdout, one line per step (a pipeline's log shows where a bake is)."""
    print(f"radiosity bake: {text}", flush=True)


def bake(args: argparse.Namespace, job: dict, job_dir: str) -> dict:
    import bpy

    outputs = OutputSet.from_dict(job["outputs"])
    notes = []
    if job["input"]:
        step(f"opening {job['input']}")
        bpy.ops.wm.open_mainfile(filepath=job["input"])
    else:
        bpy.ops.wm.read_homefile(use_empty=True)
    extension = load_extension()
    if not job["input"]:
        from scripts.demo_scene import build_demo_scene

        build_demo_scene()
    scene = bpy.context.scene
    props = scene.radiosity
    apply_options(props, args, bpy.context.view_layer)
    bpy.context.view_layer.update()  # the demo's new objects, for the estimate
    step(f"estimate: {estimate(extension, scene, bpy.context.view_layer)}")
    if args.dry_run:
        return {"summary": "dry run: nothing baked, nothing written", "notes": notes, "dry_run": True}

    save_exr, exr = props.save_exr, None
    if save_exr and outputs.target("--output"):
        exr = OutputSet.plan([("Save EXR", extension.operators.result_io.exr_path(outputs.target("--output")))])
        _write_json(os.path.join(job_dir, WORKER_OUTPUTS), exr.to_dict())  # before anything is made
        exr.reserve()
    elif save_exr:
        notes.append("Save EXR is on, but without --output no .blend is saved, so no EXR was written")

    props.save_exr = False  # the operator would write it beside the input; it goes beside the output
    bakes = extension.operators.bake.bakes
    writer = ProgressWriter(os.path.join(job_dir, PROGRESS), extension.radiosity_addon.estimates.duration)
    bakes.progress_listeners.append(writer)
    previews = PreviewWriter(job["preview_dir"]) if job.get("preview_dir") else None
    if previews is not None:
        bakes.preview_listeners.append(previews)
    try:
        step("baking")
        outcome = bpy.ops.radiosity.bake()
    except RuntimeError as error:  # the operator's ERROR report
        raise RuntimeError(one_line(error)) from None
    finally:
        props.save_exr = save_exr
        bakes.progress_listeners.remove(writer)
        if previews is not None:
            bakes.preview_listeners.remove(previews)
    if "FINISHED" not in outcome:
        raise RuntimeError("the bake did not finish")
    report = extension.operators.bake.last_report(scene)
    props.view = "BAKED"

    if exr is not None:
        image = bpy.data.images[extension.operators.names.IMAGE]
        extension.operators.result_io.save_lightmap_exr(image, exr.outputs[0].target, write_to=exr.outputs[0].staged)
    staged = outputs.staged("--output")
    if staged:
        os.unlink(staged)  # the reservation: Blender's save would keep it as a .blend1
        step("saving the .blend")
        bpy.ops.wm.save_as_mainfile(filepath=staged, copy=True, compress=True, relative_remap=True)
    if outputs.staged("--render"):
        step(f"rendering ({args.samples} samples)")
        render(scene, outputs.staged("--render"), args.samples)
    if outputs.staged("--report"):
        with open(outputs.staged("--report"), "w", encoding="utf-8") as handle:
            json.dump(report, handle, indent=2)
    solve = f"{report.get('shots') or report.get('gathers')} {'shots' if report.get('shots') else 'gathers'}"
    summary = (f"baked {len(report.get('objects', []))} objects: {report.get('texel_count'):,} texels, "
               f"{report.get('vpl_count'):,} points, {solve}, "
               f"residual {100 * report.get('residual', 0):.2f}%, {report.get('total_seconds', 0):.1f} s")
    time_limited = str(report.get("stop_reason", "")).startswith("stopped by the time limit")
    if time_limited:
        summary += f"; {report['stop_reason']}"
    return {"summary": summary, "notes": notes, "time_limited": time_limited}


def _error_line(error: BaseException) -> str:
    if isinstance(error, MemoryError):
        return "out of memory during the bake; use a larger --spacing"
    if isinstance(error, KeyboardInterrupt):
        return "interrupted"
    if isinstance(error, (Refused, OutputError, RuntimeError, ValueError)) and str(error).strip():
        return one_line(error)
    return f"unexpected {type(error).__name__}: {one_line(error)}"


def work(job_dir: str) -> int:
    """The child's whole run: every outcome becomes status.json; the exit itself must be clean."""
    job = _read_json(os.path.join(job_dir, JOB))
    try:
        args = parse_args(job["argv"])
        status = bake(args, job, job_dir)
    except BaseException as error:  # noqa: BLE001 - everything, MemoryError and KeyboardInterrupt included, is one line
        traceback.print_exc()  # into the log the parent keeps
        status = {"error": _error_line(error)}
    _write_json(os.path.join(job_dir, STATUS), status)
    for module in _registered:
        module.unregister()
        release_extension(module)
    return 0


def release_extension(package) -> None:
    """Let the bpy module exit cleanly once `package` (an extension) is unregistered; only for a
    process about to exit. Blender 4.5's bpy module hangs at exit while an operator stays registered,
    so unregistering comes first. Blender 4.2's also keeps unregistered PropertyGroup classes and
    update callbacks; their functions' globals hold the bpy module, which is then never freed, so
    Blender's exit never runs and the process crashes after Python's (exit code 139). Emptying the
    package's module namespaces breaks that chain."""
    prefix = package.__name__
    for name, module in list(sys.modules.items()):
        if name == prefix or name.startswith(prefix + "."):
            module.__dict__.clear()


def main() -> int:
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    return work(args[0])


if __name__ == "__main__":
    sys.exit(main())
