"""The live preview's colour tables (operators/view_lut.py): the lattice through the scene's colour
management, read back from `save_render`, reproduces what `save_render` makes of colours between
the nodes, and building a table leaves the scene as it was.

Tolerances, in display code values (1 = full scale):
- QUANTUM: a 16-bit PNG rounds each value to 1/65535, so a table node and a directly saved colour
  each carry half a step; two steps cover both and float rounding.
- Standard's nodes are the sRGB OETF of their values (IEC 61966-2-1), within QUANTUM.
- Between nodes, Standard (a smooth curve per channel) is within the interpolation-error bound of
  linear interpolation, h^2 max|f''| / 8 per axis, with h^2 f'' taken as the table's largest second
  difference around the cell (the trilinear error is the sum over the axes; cross terms are exact).
- AgX mixes the channels and is itself a table in Blender's configuration, so no smoothness holds
  between our nodes; its bound is the spread of the cell's eight corner nodes (an interpolation
  lies within it, and so does a transform monotonic in each channel across the cell), plus half an
  8-bit step (the finest difference the viewport's 8-bit display shows).
"""
from __future__ import annotations

import sys

import bpy
import numpy as np
import pytest

MODULE = "bl_ext.radiosity_test.radiosity_baker.operators.view_lut"
QUANTUM = 2 / 65535
# Scene-linear colours between the nodes: greys from near black to past Standard's clip, the demo's and
# the furnished blockout's albedos under a few levels of light, one emitter.
GREYS = [0.0007, 0.002, 0.01, 0.05, 0.18, 0.3, 0.7, 0.95, 1.3, 4.0]
ALBEDOS = [(0.45, 0.36, 0.27), (0.75, 0.74, 0.7), (0.55, 0.38, 0.22), (0.25, 0.35, 0.6), (0.63, 0.065, 0.05),
           (0.14, 0.45, 0.091)]
COLOURS = np.array([(g, g, g) for g in GREYS] + [tuple(a * light for a in albedo)
                                                  for albedo in ALBEDOS for light in (0.03, 0.4, 1.1, 3.0)]
                   + [(12.0, 11.0, 9.0)])


@pytest.fixture
def lut(extension):
    return sys.modules[MODULE]


def corners(lut, table: np.ndarray, exposed: np.ndarray) -> np.ndarray:
    """The eight nodes of each colour's cell, (8, N, 3)."""
    grid = table.reshape(lut.SIZE, lut.SIZE, lut.SIZE, 3)
    low = np.minimum((lut.encode(exposed) * (lut.SIZE - 1)).astype(int), lut.SIZE - 2)
    steps = [np.array([(corner >> axis) & 1 for axis in range(3)]) for corner in range(8)]
    return np.stack([grid[(low + s)[:, 2], (low + s)[:, 1], (low + s)[:, 0]] for s in steps])


def second_difference_bound(lut, table: np.ndarray, exposed: np.ndarray) -> np.ndarray:
    """Per colour, the sum over the axes of the largest |second difference| at the cell's corners / 8."""
    grid = table.reshape(lut.SIZE, lut.SIZE, lut.SIZE, 3)
    bound = np.zeros(len(exposed))
    for axis in range(3):  # grid axes: blue, green, red
        d2 = np.abs(np.diff(grid, 2, axis=axis))
        pad = [(0, 0)] * 4
        pad[axis] = (1, 1)
        d2 = np.pad(d2, pad, mode="edge")
        bound += corners(lut, d2.reshape(-1, 3), exposed).max(axis=(0, 2)) / 8
    return bound


def test_standard_nodes_are_the_srgb_curve(lut):
    scene = bpy.context.scene
    table = lut.table(scene, "VIEW")  # Solid mode's colour management: the display's Standard view
    expected = lut.srgb_encode(lut.lattice())
    assert np.abs(table - expected).max() <= QUANTUM


def test_standard_between_nodes_within_the_interpolation_bound(lut):
    scene = bpy.context.scene
    scene.view_settings.view_transform = "Standard"
    table = lut.table(scene, "RENDER")
    direct = lut.through_scene(scene, COLOURS)
    error = np.abs(lut.lookup(table, COLOURS) - direct).max(axis=1)
    bound = second_difference_bound(lut, table, COLOURS) + QUANTUM
    assert np.all(error <= bound), (error / bound).max()
    assert np.abs(direct - lut.srgb_encode(COLOURS)).max() <= QUANTUM  # the direct save is Standard's curve


def test_agx_with_exposure_between_nodes_within_the_cell_spread(lut):
    scene = bpy.context.scene
    view = scene.view_settings
    view.view_transform, view.exposure = "AgX", 1.0
    table = lut.table(scene, "RENDER")
    scale = lut.exposure_scale(scene, "RENDER")
    assert scale == 2.0
    direct = lut.through_scene(scene, COLOURS)
    nodes = corners(lut, table, COLOURS * scale)
    error = np.abs(lut.lookup(table, COLOURS * scale) - direct)
    bound = nodes.max(axis=0) - nodes.min(axis=0) + QUANTUM + 0.5 / 255
    assert np.all(error <= bound), (error / bound).max()
    assert np.abs(direct - lut.srgb_encode(COLOURS)).max() > 0.05  # AgX is not Standard: the scene's view is applied


def test_material_preview_kind_ignores_exposure_and_gamma(lut):
    """Material Preview without the scene's world shows the view transform and look only (Blender's
    draw_color_management.cc); Rendered applies exposure and gamma too."""
    scene = bpy.context.scene
    view = scene.view_settings
    plain = lut.through_scene(scene, COLOURS)
    view.exposure, view.gamma = 1.5, 1.4
    assert np.abs(lut.through_scene(scene, COLOURS, "LOOK") - plain).max() <= QUANTUM
    assert np.abs(lut.through_scene(scene, COLOURS, "RENDER") - plain).max() > 0.05


def test_a_table_leaves_the_scene_as_it_was(lut):
    scene = bpy.context.scene
    view, output = scene.view_settings, scene.render.image_settings
    view.view_transform = "AgX"
    view.look = "AgX - Punchy"
    view.exposure, view.gamma, view.use_curve_mapping = 0.7, 1.2, True
    output.file_format, output.color_depth = "OPEN_EXR", "32"
    scene.render.dither_intensity = 0.6

    def state():
        return (view.view_transform, view.look, view.exposure, view.gamma, view.use_curve_mapping,
                output.file_format, output.color_depth, output.color_management, scene.render.dither_intensity,
                len(bpy.data.images), scene.display_settings.display_device)

    before = state()
    for kind in lut.KINDS:
        lut.table(scene, kind)
    assert state() == before
