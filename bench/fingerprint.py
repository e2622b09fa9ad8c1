"""Every lightmap and report figure of seven engine bakes, to show that a change of the code's shape
changed no output (the dense, hierarchical and shooting solves; texel-exact and two-level; an
emitter, lamps and the sky; a furnace):

    .venv-engine/bin/python -m bench.fingerprint /tmp/after.npz --against /tmp/before.npz   # 1-3 minutes

Writes OUT (numpy .npz) and, given --against, lists what differs from it, ending with the count of
figures that differ beyond 1e-9 of their size (a key only one side has counts too). Timings and
preview times are left out: they differ on every run.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.scene import Lamp, Scene
from radiosity_addon.settings import BakeSettings

VARYING = ("seconds", "preview_seconds")


def lamps_and_sky() -> Scene:
    """The Cornell box without its emitter, lit by a soft point lamp, a sun and a dim sky."""
    box = scenes.cornell_box()
    surfaces = [dataclasses.replace(s, emission=np.zeros_like(s.emission)) for s in box.surfaces]
    return Scene(surfaces, [Lamp("bulb", "point", power=200.0, position=(0.0, 0.0, 1.6), radius=0.1),
                            Lamp("sun", "sun", power=2.0, direction=(0.3, 0.6, -0.7))], np.array([0.1, 0.12, 0.2]))


CASES = {
    "cornell_single": (scenes.cornell_box, BakeSettings(spacing=0.1)),
    "cornell_two_level": (scenes.cornell_box, BakeSettings(spacing=0.15, texel_size=0.04)),
    "doorway": (scenes.doorway_rooms, BakeSettings(spacing=0.15, texel_size=0.06)),
    "office": (lambda: scenes.office(4, 2), BakeSettings(spacing=0.25, texel_size=0.1)),
    "furnace": (scenes.furnace_cube, BakeSettings(spacing=1 / 8)),
    "lamps_sky": (lamps_and_sky, BakeSettings(spacing=0.12, texel_size=0.05)),
    "cornell_shooting": (scenes.cornell_box, BakeSettings(spacing=0.1, max_shots=40)),
}


def fingerprint() -> dict[str, np.ndarray]:
    out = {}
    for name, (make, settings) in CASES.items():
        result = bake(make(), settings)
        for index, lightmap in enumerate(result.lightmaps):
            if lightmap is not None:
                out[f"{name}/{index}/pixels"], out[f"{name}/{index}/uv"] = lightmap.pixels, lightmap.uv
        for key, value in dataclasses.asdict(result.report).items():
            if key not in VARYING:
                out[f"{name}/report/{key}"] = np.array(value if isinstance(value, (int, float, bool)) else repr(value))
        out[f"{name}/element_radiosity"] = result.element_radiosity
        print(name, result.report.vpl_count, result.report.texel_count, result.report.stop_reason, flush=True)
    return out


def differences(old: dict, new: dict) -> int:
    bad = 0
    for key in sorted(set(old) | set(new)):
        if key not in old or key not in new:
            print("only one side has", key)
            bad += 1
            continue
        a, b = np.asarray(old[key]), np.asarray(new[key])
        if a.dtype.kind in "fc" and a.shape == b.shape:
            gap = float(np.max(np.abs(a - b))) if a.size else 0.0
            if gap > 0:
                print("differs", key, gap)
            bad += gap > 1e-9 * max(1.0, float(np.abs(a).max()) if a.size else 1.0)
        elif a.shape != b.shape or not (a == b).all():
            print("differs", key, a, b)
            bad += 1
    return bad


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="the .npz to write")
    parser.add_argument("--against", help="an earlier fingerprint to compare with")
    args = parser.parse_args(argv)
    new = fingerprint()
    np.savez_compressed(args.out, **new)
    if args.against:
        with np.load(args.against) as old:
            bad = differences(dict(old), new)
        print(f"differences beyond 1e-9: {bad} of {len(new)}")
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
