"""Where our texel error on the Cornell box comes from: one bake against a Cycles reference in its
own lightmap texels, the squared error split by surface and by texels along the blocks' bases.

    .venv/bin/python -m bench.error_sources [--spacing 0.1] [--samples 2048] [--out DIR]   # ~2 min

Prints the split and writes DIR/error_sources.json (default bench/results/, stamped). The reference is the accuracy study's (two Cycles
bakes, plain and mirrored layout; bench/accuracy_study.py `cycles_reference`), the error the study's
relative one: our luminance minus the reference's, over the mean reference luminance.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from bench import results
from bench.accuracy_study import cycles_reference, our_values, run_ours, texels_of
from bench.results import RESULTS
from radiosity_addon.scenes import CORNELL_BLOCKS, cornell_box
from radiosity_addon.settings import BakeSettings

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def surface_class(position: np.ndarray, normal: np.ndarray, surface: int) -> str:
    if surface > 0:
        return "blocks"
    if normal[2] > 0.9:
        return "floor"
    if normal[2] < -0.9:
        return "ceiling and light"
    return "walls"


def near_block_base(position: np.ndarray, normal: np.ndarray, surface: int, reach: float) -> bool:
    """A floor texel within `reach` of a block's footprint outline, or a block texel that low."""
    if surface > 0:
        return bool(position[2] <= reach)
    if normal[2] < 0.9:
        return False
    for low, high in CORNELL_BLOCKS.values():
        (x0, y0), (x1, y1) = low[:2], high[:2]
        outside = np.hypot(max(x0 - position[0], 0.0, position[0] - x1), max(y0 - position[1], 0.0, position[1] - y1))
        inside = min(position[0] - x0, x1 - position[0], position[1] - y0, y1 - position[1])
        if (inside if outside == 0 else outside) <= reach:
            return True
    return False


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Split our texel error on the Cornell box by where it is")
    parser.add_argument("--spacing", type=float, default=0.1)
    parser.add_argument("--samples", type=int, default=2048, help="Cycles samples per reference bake")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    from bench.cycles_ref import CyclesBaker

    # The accuracy study's bake at this spacing: threshold 1e-3, visibility on, the solve "auto" picks.
    result, _, _ = run_ours(cornell_box, BakeSettings(spacing=args.spacing, threshold=1e-3, visibility="on"), runs=1)
    scene = cornell_box()
    texels = [texels_of(s, lm, k) for k, (s, lm) in enumerate(zip(scene.surfaces, result.lightmaps))]
    ref = cycles_reference(CyclesBaker(scene, result.lightmaps), texels, args.samples)
    cover = ref["cover"]
    ours = np.concatenate([our_values(lm, t["texel"]) for lm, t in zip(result.lightmaps, texels)])[cover]
    position = np.concatenate([t["position"] for t in texels])[cover]
    normal = np.concatenate([t["normal"] for t in texels])[cover]
    surface = np.concatenate([np.full(len(t["texel"]), k) for k, t in enumerate(texels)])[cover]
    truth = ref["truth"] @ LUMINANCE
    error = (ours @ LUMINANCE - truth) / truth.mean()
    total = float(np.sum(error**2))
    classes = np.array([surface_class(p, n, s) for p, n, s in zip(position, normal, surface)])
    contact = np.array([near_block_base(p, n, s, 0.5 * args.spacing + 1e-9) for p, n, s in zip(position, normal, surface)])
    split = {
        name: {"texels": int(mask.sum()), "share_of_squared_error": float(np.sum(error[mask] ** 2) / total),
               "rel_rmse": float(np.sqrt(np.mean(error[mask] ** 2))), "mean_rel": float(error[mask].mean())}
        for name, mask in [(c, classes == c) for c in sorted(set(classes))] + [("within half a texel of a block's base", contact)]
    }
    data = {
        "spacing": args.spacing, "reference_samples": args.samples, "texels": int(len(error)),
        "rel_rmse": float(np.sqrt(np.mean(error**2))), "rel_rmse_without_block_bases": float(np.sqrt(np.mean(error[~contact] ** 2))),
        "reference_rel_floor": ref["floor"] / float(ref["truth"].mean()), "split": split,
    }
    print(f"Cornell box, spacing {args.spacing:g}: {data['texels']} texels, relative RMSE {data['rel_rmse']:.2%} "
          f"({data['rel_rmse_without_block_bases']:.2%} without the texels along the blocks' bases; reference floor "
          f"{data['reference_rel_floor']:.2%})")
    for name, row in split.items():
        print(f"  {name:40s} {row['texels']:5d} texels  {row['share_of_squared_error']:5.0%} of the squared error  "
              f"RMSE {row['rel_rmse']:.2%}  mean {row['mean_rel']:+.2%}")
    results.write(args.out / "error_sources.json", data, results.command_line(__spec__.name, argv))
    print(f"wrote {args.out / 'error_sources.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
