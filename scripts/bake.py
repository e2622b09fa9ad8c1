"""Bake radiosity headless.

    python scripts/bake.py [FILE.blend] [options]                 (the bpy module)
    blender -b FILE.blend --python scripts/bake.py -- [options]   (Blender; options after --)

Without FILE (and with no file loaded) it bakes the built-in demo scene, a Cornell-like box.
Outputs are written only after the bake, render and save all succeeded. Any failure prints one
line on stderr and exits 1.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
EXTENSION_ID = "radiosity_baker"


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="bake.py", description="Bake radiosity into a .blend's materials.")
    parser.add_argument("file", nargs="?", help=".blend to bake (default: the loaded file, else the demo scene)")
    parser.add_argument("--quality", choices=("draft", "medium", "high", "reference"),
                        help="a quality preset: spacing relative to the scene's size and a threshold (default: the file's setting)")
    parser.add_argument("--spacing", type=float, help="point spacing in scene units (overrides --quality)")
    parser.add_argument("--threshold", type=float, help="stop at this residual (fraction of emitted light)")
    parser.add_argument("--visibility", choices=("auto", "on", "off"))
    for effect in ("colour", "interreflection", "unreachable"):
        parser.add_argument(f"--{effect}", choices=("auto", "on", "off"), help=f"override the automatic {effect} decision")
    parser.add_argument("--store", choices=("irradiance", "radiosity"),
                        help="what the lightmap holds: the light arriving (default; materials multiply it by their "
                             "colour) or the light leaving, colour included (for engines that expect it)")
    parser.add_argument("--time-limit", type=float, help="seconds of shooting at most")
    parser.add_argument("--report", help="write the bake report as JSON here")
    parser.add_argument("--output", help="save the baked .blend here")
    parser.add_argument("--render", help="render the baked result with Cycles to this PNG")
    parser.add_argument("--samples", type=int, default=16, help="Cycles samples for --render (default 16)")
    return parser.parse_args(argv)


def script_args() -> list[str]:
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1:]
    if Path(sys.argv[0]).resolve() == Path(__file__).resolve():
        return sys.argv[1:]
    return []


def load_extension():
    """The extension's package: the installed and enabled one if Blender has it, else the repo's own."""
    for name, module in list(sys.modules.items()):
        if name.startswith("bl_ext.") and name.endswith("." + EXTENSION_ID):
            return module
    spec = importlib.util.spec_from_file_location(
        EXTENSION_ID, REPO / "__init__.py", submodule_search_locations=[str(REPO)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[EXTENSION_ID] = module
    spec.loader.exec_module(module)
    module.register()
    return module


def render(scene, path: str, samples: int) -> None:
    import bpy

    sys.path.insert(0, str(REPO / "scripts"))
    from demo_scene import default_camera

    temporary = None
    if scene.camera is None:
        temporary = default_camera(scene)
        scene.camera = temporary
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.max_bounces = 1  # the baked view is pure emission
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = path
    try:
        bpy.ops.render.render(write_still=True, scene=scene.name)
    finally:
        if temporary is not None:
            scene.camera = None
            bpy.data.objects.remove(temporary, do_unlink=True)
    if not os.path.exists(path):
        raise RuntimeError(f"render wrote no image to {path}")


def run(args: argparse.Namespace) -> None:
    import bpy

    if args.file:
        if not os.path.exists(args.file):
            raise RuntimeError(f"no such file: {args.file}")
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.file))
    demo = not args.file and not bpy.data.filepath
    if demo:
        bpy.ops.wm.read_homefile(use_empty=True)
    extension = load_extension()
    if demo:
        sys.path.insert(0, str(REPO / "scripts"))
        from demo_scene import build_demo_scene

        build_demo_scene()
    scene = bpy.context.scene
    props = scene.radiosity
    if args.quality is not None:
        props.quality = args.quality.upper()
    if args.spacing is not None or args.threshold is not None:
        if props.quality != "CUSTOM":  # keep the preset's other value
            props.spacing, props.threshold = props.effective_spacing_and_threshold(bpy.context.view_layer)
        props.quality = "CUSTOM"
    if args.spacing is not None:
        props.spacing = args.spacing
    if args.threshold is not None:
        props.threshold = args.threshold
    if args.visibility is not None:
        props.visibility = args.visibility
    if args.time_limit is not None:
        props.time_limit = args.time_limit
    if args.store is not None:
        props.store = args.store
    for effect in ("colour", "interreflection", "unreachable"):
        if getattr(args, effect) is not None:
            setattr(props, effect, getattr(args, effect))

    messages = []
    try:
        outcome = bpy.ops.radiosity.bake()
    except RuntimeError as error:  # the operator's ERROR report
        raise RuntimeError(str(error).strip().removeprefix("Error: ").strip()) from None
    if "FINISHED" not in outcome:
        raise RuntimeError("the bake did not finish " + " ".join(messages))
    report = extension.operators.bake.last_report(scene)
    props.view = "BAKED"

    with tempfile.TemporaryDirectory(prefix="radiosity_bake_") as staging:
        staged = {}
        if args.render:
            staged[args.render] = os.path.join(staging, "render.png")
            render(scene, staged[args.render], args.samples)
        if args.output:
            staged[args.output] = os.path.join(staging, "out.blend")
            bpy.ops.wm.save_as_mainfile(filepath=staged[args.output], copy=True, compress=True)
        if args.report:
            staged[args.report] = os.path.join(staging, "report.json")
            with open(staged[args.report], "w", encoding="utf-8") as handle:
                json.dump(report, handle, indent=2)
        for target, source in staged.items():
            os.makedirs(os.path.dirname(os.path.abspath(target)), exist_ok=True)
            os.replace(source, target) if _same_device(source, target) else _copy(source, target)
    print(f"baked {len(report.get('objects', []))} objects: {report.get('vpl_count')} points, "
          f"{report.get('shots') or report.get('gathers')} {'shots' if report.get('shots') else 'gathers'}, residual {100 * report.get('residual', 0):.2f}%, "
          f"{report.get('total_seconds', 0):.1f} s")


def _same_device(source: str, target: str) -> bool:
    return os.stat(source).st_dev == os.stat(os.path.dirname(os.path.abspath(target))).st_dev


def _copy(source: str, target: str) -> None:
    import shutil

    shutil.copyfile(source, target)


def main() -> int:
    try:
        args = parse_args(script_args())
    except SystemExit as exit_:
        return int(exit_.code or 0)
    try:
        run(args)
    except Exception as error:  # one clear line, nothing written
        message = " ".join(str(error).split()) or type(error).__name__
        print(f"radiosity bake failed: {message}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    if code:
        sys.exit(code)
