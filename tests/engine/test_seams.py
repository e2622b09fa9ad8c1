"""Seams: where a mesh edge splits two lightmap charts and the faces meet smoothly, the bilinear
reads on both sides of the edge agree (seams.py stitches them); the rest of the lightmap keeps its
light."""
from __future__ import annotations

import numpy as np
import pytest
from test_real_meshes import smooth_sphere

from radiosity_addon.bake import bake
from radiosity_addon.lightmaps.seams import find_seams, seam_mismatch, stitch
from radiosity_addon.scene import Lamp, Scene
from radiosity_addon.settings import BakeSettings
from radiosity_addon.stages import texels

SUN = Lamp("sun", "sun", power=3.0, direction=np.array([-0.3, -0.2, -1.0]))


def mismatch(result, scene) -> tuple[np.ndarray, int]:
    """Per sample point of every smooth split edge: |side a - side b| over the lightmap's mean."""
    values, edges = [], 0
    for surface, lightmap in zip(scene.surfaces, result.lightmaps):
        seams = find_seams(surface, lightmap.uv, (lightmap.width, lightmap.height))
        a, b = seam_mismatch(lightmap.pixels[..., :3], seams)
        covered = lightmap.pixels[..., 3] > 0
        values.append(np.abs(a - b).max(axis=1) / lightmap.pixels[covered][:, :3].mean())
        edges += seams.edges
    return np.concatenate(values), edges


@pytest.mark.parametrize("rows, columns, texel_size", [(48, 96, 0.02), (48, 96, 0.1)],
                         ids=["texels finer than faces", "faces finer than texels"])
def test_smooth_split_edges_agree_on_both_sides(rows, columns, texel_size, monkeypatch):
    """A finely cut sphere (faces 3.75 degrees apart) under a sun (direct light only, so the light is
    continuous across every edge): xatlas cuts it into charts along edges within SMOOTH_DEGREES. Unstitched, the two sides' bilinear reads
    differ by up to a texel's change in light (over 5% at the 95th percentile here); stitched,
    they agree within the least squares' residual: the pull of each texel towards its own value
    against STITCH_WEIGHT, 1 / 100 of the step, so 1% at the 95th percentile and 2% at worst. The
    mean light stays within 0.5% (stitching moves only the texels the seams read)."""
    scene = Scene([smooth_sphere(rows, columns)], [SUN])
    settings = BakeSettings(spacing=0.2, texel_size=texel_size, interreflection="off")
    stitched = bake(scene, settings)
    gap, edges = mismatch(stitched, scene)
    monkeypatch.setattr(texels, "stitch", lambda image, *rest: image)
    raw = bake(scene, settings)
    raw_gap, _ = mismatch(raw, scene)
    assert edges > 20
    assert np.percentile(raw_gap, 95) > 0.05
    assert np.percentile(gap, 95) < 0.01 and gap.max() < 0.02, (np.percentile(gap, 95), gap.max())
    assert covered_mean(stitched) == pytest.approx(covered_mean(raw), rel=0.005)


def covered_mean(result) -> float:
    """The mean colour channel over the first lightmap's covered texels (alpha > 0)."""
    pixels = result.lightmaps[0].pixels
    return float(pixels[pixels[..., 3] > 0][:, :3].mean())


def test_creases_are_not_stitched():
    """A box of shared corners (one mesh) under a sun: its faces meet at 90 degrees, so every split
    edge is a crease, where each side keeps its own face's light: no sample is stitched and the
    lightmap is the unstitched one, bit for bit."""
    from radiosity_addon.scene import Surface

    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=float)
    faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]  # outward
    scene = Scene([Surface("box", corners, np.array(faces), (0.8, 0.8, 0.8), (0, 0, 0))], [SUN])
    settings = BakeSettings(spacing=0.125, interreflection="off")
    result = bake(scene, settings)
    lightmap = result.lightmaps[0]
    seams = find_seams(scene.surfaces[0], lightmap.uv, (lightmap.width, lightmap.height))
    assert seams.crease_edges >= 7 and len(seams) == 0  # a box unfolds with at least 7 of its 12 edges cut
    image = lightmap.pixels[..., :3]
    assert stitch(image, lightmap.pixels[..., 3] > 0, seams) is image
