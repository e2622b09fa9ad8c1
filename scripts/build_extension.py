"""Build the Radiosity Baker extension zips with Blender's own extension tool.

    python scripts/build_extension.py                       # every platform, cp311 and cp313
    python scripts/build_extension.py --platform linux-x64 --python 3.11 --output-dir /tmp/out

Steps: download the embreex and xatlas wheels (binary only, no dependencies; numpy is Blender's)
into wheels/ (git-ignored, reused between runs), copy the extension source into a build folder,
write the `wheels` and `platforms` lists into that copy's blender_manifest.toml (the committed
manifest stays wheel-free and valid), then run `blender_ext.py build --split-platforms`.
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BUNDLED = ("embreex", "xatlas")  # the engine's wheels the extension carries; numpy is Blender's
# Blender platform -> pip --platform tags (pip also accepts older manylinux/macOS versions of these).
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-x64": ["macosx_14_0_x86_64"],
    "macos-arm64": ["macosx_14_0_arm64"],
}
PYTHONS = ("3.11", "3.13")  # Blender 4.2-5.0 and 5.1+
# Folders and files that never go into the extension (the manifest's paths_exclude_pattern says the same).
COPY_IGNORE = shutil.ignore_patterns(
    ".*", "__pycache__", "*.zip", "tests", "bench", "docs", "scripts", "dist", "build", "wheels", "out"
)


def blender_ext_tool() -> Path:
    """Find blender_ext.py inside the installed bpy module."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise SystemExit("error: the bpy module is not installed in this Python (pip install bpy==5.0.1)")
    bpy_dir = Path(spec.origin).parent
    found = sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise SystemExit(f"error: blender_ext.py not found under {bpy_dir}")
    return found[-1]


def bundled_pins(requirements: Path = REPO / "requirements-engine.txt") -> list[str]:
    """The `name==version` pins of the bundled packages, from the one file that pins them."""
    pins = {}
    for line in requirements.read_text(encoding="utf-8").splitlines():
        requirement = line.split("#", 1)[0].strip()
        if "==" in requirement:
            pins[requirement.split("==", 1)[0].strip()] = requirement
    missing = [name for name in BUNDLED if name not in pins]
    if missing:
        raise SystemExit(f"error: {requirements.name} pins no exact version of {', '.join(missing)}")
    return [pins[name] for name in BUNDLED]


def download_wheels(platforms: list[str], pythons: list[str], wheel_dir: Path) -> list[Path]:
    """pip download each package for each (platform, python); returns the wheel files."""
    wheel_dir.mkdir(parents=True, exist_ok=True)
    wheels: set[Path] = set()
    packages = bundled_pins()
    for platform in platforms:
        for python in pythons:
            abi = "cp" + python.replace(".", "")
            for package in packages:
                name = package.split("==")[0]
                version = package.split("==")[1]
                pattern = f"{name}-{version}-{abi}-{abi}-*"
                have = [w for w in wheel_dir.glob(pattern + ".whl") if _wheel_fits(w, platform)]
                if not have:
                    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "--no-deps",
                           "--python-version", python, "--implementation", "cp", "--abi", abi,
                           "--dest", str(wheel_dir), package]
                    for tag in PLATFORM_TAGS[platform]:
                        cmd += ["--platform", tag]
                    subprocess.run(cmd, check=True)
                    have = [w for w in wheel_dir.glob(pattern + ".whl") if _wheel_fits(w, platform)]
                if not have:
                    raise SystemExit(f"error: no {package} wheel for {platform} / Python {python}")
                wheels.add(sorted(have)[-1])
    return sorted(wheels)


def _wheel_fits(wheel: Path, platform: str) -> bool:
    tag = wheel.stem.rsplit("-", 1)[-1]
    return {
        "linux-x64": lambda t: "linux" in t and "x86_64" in t,
        "windows-x64": lambda t: t == "win_amd64",
        "macos-x64": lambda t: "macosx" in t and ("x86_64" in t or "universal2" in t),
        "macos-arm64": lambda t: "macosx" in t and ("arm64" in t or "universal2" in t),
    }[platform](tag)


def write_build_manifest(source: Path, target: Path, wheels: list[str], platforms: list[str]) -> None:
    """Copy the manifest with `platforms` and `wheels` set (top-level keys, before any table)."""
    text = source.read_text(encoding="utf-8")
    text = re.sub(r"(?m)^platforms\s*=.*\n", "", text)
    text = re.sub(r"(?ms)^wheels\s*=\s*\[.*?\]\n", "", text)
    lines = ["platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
             "wheels = ["] + [f'  "{w}",' for w in wheels] + ["]", ""]
    first_table = re.search(r"(?m)^\[", text)
    cut = first_table.start() if first_table else len(text)
    target.write_text(text[:cut] + "\n".join(lines) + "\n" + text[cut:], encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--platform", action="append", choices=sorted(PLATFORM_TAGS),
                        help="only this Blender platform (repeatable; default: all)")
    parser.add_argument("--python", action="append", choices=PYTHONS, help="only this Python (default: both)")
    parser.add_argument("--output-dir", default=str(REPO / "dist"), help="where the zips go (default: dist/)")
    parser.add_argument("--wheel-dir", default=str(REPO / "wheels"), help="wheel cache (default: wheels/)")
    args = parser.parse_args(argv)
    platforms = args.platform or list(PLATFORM_TAGS)
    pythons = args.python or list(PYTHONS)

    wheels = download_wheels(platforms, pythons, Path(args.wheel_dir))
    output = Path(args.output_dir).resolve()
    output.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="radiosity_build_") as tmp:
        stage = Path(tmp) / "radiosity_baker"
        shutil.copytree(REPO, stage, ignore=COPY_IGNORE)
        (stage / "wheels").mkdir()
        for wheel in wheels:
            shutil.copy2(wheel, stage / "wheels" / wheel.name)
        write_build_manifest(REPO / "blender_manifest.toml", stage / "blender_manifest.toml",
                             [f"./wheels/{w.name}" for w in wheels], platforms)
        tool = blender_ext_tool()
        subprocess.run([sys.executable, str(tool), "validate", str(stage)], check=True)
        subprocess.run([sys.executable, str(tool), "build", "--split-platforms",
                        "--source-dir", str(stage), "--output-dir", str(output)], check=True)
    for zip_path in sorted(output.glob("radiosity_baker-*.zip")):
        print(zip_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
