"""Render-space checks: a bake rendered through its lightmaps against Cycles path tracing the same
scene from the same camera (bench/render_compare.py), as an artist judges it, and the comparison's
own parts on images whose answers are known."""
from __future__ import annotations

import math

import bpy
import numpy as np
import pytest

from bench.render_compare import compare, diffuse_only, edge_pixels, figures, render
from scripts.demo_scene import build_furniture_scene, clear_scene, principled_material, quad_object
from test_bake_operator import snapshot
from test_lamps_textures_world import add_lamp, set_world

# The furniture check's renders: small enough for CI (the legs are still a pixel or two wide).
SIZE = (160, 100)
SAMPLES = 32  # Cycles' samples per pixel for each of the reference's two seeds
OURS_SAMPLES = 8  # the baked view is emission: its only noise is the pixel filter's jitter
IMAGE_RMSE, EDGE_RMSE = 0.03, 0.06  # what a bake at the default preset must reach (pixel RMSE)


def test_figures_of_known_images():
    """A step from 1 to 2 between columns 19 and 20 of a 40 x 40 image. A pixel of 1 whose 9 x 9
    window holds k columns of 2 has a neighbourhood mean of 1 + k / 9 and is an edge when
    k / 9 > 0.15 (1 + k / 9), k >= 2: columns 17 to 19. A pixel of 2 with j columns of 1 is one when
    j / 9 > 0.15 (2 - j / 9), j >= 3: columns 20 and 21. An image 10% too bright everywhere has a
    mean ratio of 1.1 and an RMSE of 0.1 sqrt(mean(r^2)) / mean(r): 0.1 sqrt(2.5) / 1.5 over the
    image, 0.1 sqrt(11 / 5) / 1.4 over the edges (three columns of 1, two of 2); no pixel is more
    than 25% off; with half the image 50% too bright, half the pixels are."""
    reference = np.ones((40, 40))
    reference[:, 20:] = 2.0
    mask = np.ones_like(reference, dtype=bool)
    edges = edge_pixels(reference, mask)
    assert (edges == edges[:1]).all() and list(np.flatnonzero(edges[0])) == [17, 18, 19, 20, 21]
    f = figures(1.1 * reference, reference, mask, edges)
    assert f["rmse"] == pytest.approx(0.1 * math.sqrt(2.5) / 1.5, rel=1e-9)
    assert f["edge_rmse"] == pytest.approx(0.1 * math.sqrt(11 / 5) / 1.4, rel=1e-9)
    assert f["mean_ratio"] == pytest.approx(1.1, rel=1e-9) and f["off_share"] == 0.0
    half = reference.copy()
    half[:20] *= 1.5
    assert figures(half, reference, mask, edges)["off_share"] == pytest.approx(0.5)


def test_two_seeds_give_the_noise_and_the_covered_pixels():
    """Seeds drawn as truth + independent grey noise of sigma (the same in each channel, so in
    luminance too): the noise figure (one seed against their mean) estimates the RMSE of the truth
    against that mean, sigma / sqrt(2) over the mean (within 2%, for 38,000 pixels); pixels with
    alpha under 1 in any render are left out."""
    rng = np.random.default_rng(1)
    truth = np.ones((200, 200, 4))
    sigma = 0.05
    first, second = (truth + np.concatenate([np.repeat(rng.normal(0, sigma, (200, 200, 1)), 3, axis=2),
                                             np.zeros((200, 200, 1))], axis=2) for _ in range(2))
    first[:10, :, 3] = 0.5
    result, mask, _ = compare([truth], first, second)
    assert result["pixels"] == 190 * 200 and not mask[:10].any()
    assert result["noise"]["rmse"] == pytest.approx(sigma / math.sqrt(2), rel=0.02)
    assert result["rmse"] == pytest.approx(sigma / math.sqrt(2), rel=0.02)  # the truth scores what the noise says


def test_diffuse_only_follows_the_albedo_rule_and_restores_the_file():
    """A quad under a sun straight above (S W/m^2, a black world) reflects radiance rho S / pi: in
    the diffuse-only view a Principled BSDF of base b, metallic m and transmission t has rho =
    b (1 - m)(1 - t) exactly (a sun casts no noise on a flat quad, only its edges are filtered),
    and every node and link is as it was after."""
    clear_scene()
    set_world()
    material = principled_material("Half Metal", (0.8, 0.6, 0.4))
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Metallic"].default_value = 0.5
    bsdf.inputs["Transmission Weight"].default_value = 0.25
    quad_object("Quad", [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], material)
    sun = 2.0
    add_lamp("SUN", (0, 0, 3), energy=sun, angle=0.0)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.type, camera.data.ortho_scale = "ORTHO", 1.0
    camera.location = (0, 0, 2)
    bpy.context.scene.collection.objects.link(camera)
    bpy.context.scene.camera = camera
    before = snapshot()
    with diffuse_only():
        image = render(bpy.context.scene, 4, 0, (16, 16))
    assert snapshot() == before
    expected = np.array([0.8, 0.6, 0.4]) * 0.5 * 0.75 * sun / math.pi
    np.testing.assert_allclose(image[..., :3].reshape(-1, 3), np.tile(expected, (256, 1)), rtol=1e-4)
    assert (image[..., 3] == 1.0).all()


def test_furniture_blockout_renders_as_cycles_at_the_default_preset():
    """The furniture blockout (scripts/demo_scene.py: a table and a chair under a low sun, a softbox,
    a dim sky), baked by the operator at the default preset and rendered through its lightmaps, is
    within 3% of Cycles path tracing (pixel RMSE over the reference's mean) over the image and within
    6% over the shadow-edge and contact pixels.

    The tolerance. With R the mean of Cycles' two seeds and o ours, o - R = (o - T) + (T - R) for
    the truth T: the bake's error, R's noise and ours' own noise (the pixel filter's jitter) are
    independent, so the squared RMSEs add, measured^2 = bake^2 + noise_R^2 + noise_o^2, with both
    noises estimated from the renders' second seeds (bench/render_compare.py). The bake stops with up
    to its Error Bound of the emitted light unshot (the default preset's threshold), a bias of at
    most that share of the light. So the bake is within `target` when
        measured <= sqrt((target + threshold)^2 + noise_R^2 + noise_o^2),
    target being 3% over the image and 6% over the edges; nothing here is fitted to what the bake
    prints. The noise at 32 samples is about 2% (image) and 2.5% (edges)."""
    build_furniture_scene()
    bpy.context.view_layer.update()
    props = bpy.context.scene.radiosity
    assert props.quality == "MEDIUM"  # the default preset
    threshold = props.resolve(bpy.context.view_layer).threshold
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    from bench.render_compare import compare_renders

    result = compare_renders(bpy.context.scene, SAMPLES, ours_samples=OURS_SAMPLES, size=SIZE).figures
    print("furniture blockout at the default preset:", {k: result[k] for k in ("rmse", "edge_rmse", "mean_ratio", "off_share")},
          "noise", result["noise"], "ours' noise", result["ours_noise"])
    assert result["edge_pixels"] > 0.03 * result["pixels"]  # the legs' and the chair's shadows are in view
    for key, target in (("rmse", IMAGE_RMSE), ("edge_rmse", EDGE_RMSE)):
        bound = math.sqrt((target + threshold) ** 2 + result["noise"][key] ** 2 + result["ours_noise"][key] ** 2)
        assert result[key] <= bound, (key, result[key], bound)
