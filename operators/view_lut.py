"""The scene's colour management as a lookup table, for the live preview to show what the viewport
shows of the finished bake.

The viewport shows scene-linear light through one of three colour managements (Blender's
draw_color_management.cc): Solid and Wireframe through the display's default view ("VIEW":
Standard, no look, exposure or curves); Material Preview without the scene's lights and world
through the scene's view transform and look only ("LOOK"); Rendered, or Material Preview with the
scene's lights or world, through all of the scene's settings ("RENDER": exposure, gamma, curves,
white balance too). `kind_of` picks one as Blender does.

A table is a lattice of SIZE^3 scene-linear colours through the colour management, read back as the
display's code values. It is made by writing the lattice into a float image and saving it with
`Image.save_render(scene=...)`, which applies the scene's colour management as a render's output
does, as a 16-bit PNG, and loading that back as data. The lattice is log-encoded, each channel
alike: a channel's exposed value e (scene-linear x 2^exposure, for RENDER; x 1 otherwise) lies at
lattice coordinate u = log2(e / OFFSET + 1) / RANGE, 0 at black, nodes STOPS_PER_NODE stops apart
above OFFSET, linear below it. Node WHITE_NODE is e = 1 exactly, where Standard clips: a clip
between nodes would cost interpolation error (up to 8 of 255 with 33 nodes), a clip on a node
costs none. Values past the top node (257, 16 stops over 1) read as the top node.

`lookup` interpolates a table trilinearly as the preview's shader does (preview.py), so what is
tested here headless is what the GPU draws. Between nodes the error of linear interpolation is
about an eighth of the second difference of the table across a cell on each axis (the
interpolation-error bound h^2 f''/8 with f'' estimated by the second difference over h^2); with
33 nodes that is at most 0.65 of 255 on Standard's curve (sRGB), measured in tests/blender/test_view_lut.py.
"""
from __future__ import annotations

import contextlib
import os
import tempfile

import bpy
import numpy as np

SIZE = 33  # nodes per channel
STOPS_PER_NODE = 0.5
WHITE_NODE = 16  # the node at e = 1
OFFSET = 1.0 / (2.0 ** (WHITE_NODE * STOPS_PER_NODE) - 1.0)
RANGE = (SIZE - 1) * STOPS_PER_NODE  # stops of 1 + e / OFFSET from the first node to the last
KINDS = ("VIEW", "LOOK", "RENDER")


def encode(exposed: np.ndarray) -> np.ndarray:
    """Lattice coordinates in [0, 1] of exposed values (clamped to the lattice)."""
    return np.clip(np.log2(np.maximum(exposed, 0.0) / OFFSET + 1.0) / RANGE, 0.0, 1.0)


def decode(u: np.ndarray) -> np.ndarray:
    """Exposed values at lattice coordinates in [0, 1]."""
    return OFFSET * (2.0 ** (np.asarray(u, dtype=np.float64) * RANGE) - 1.0)


def lattice(size: int = SIZE) -> np.ndarray:
    """The lattice's exposed values, (size^3, 3), red fastest, then green, then blue: the rows of
    a (size^2) x size image, and the layout `lookup` and the shader index."""
    values = decode(np.linspace(0.0, 1.0, size))
    blue, green, red = np.meshgrid(values, values, values, indexing="ij")
    return np.stack([red.ravel(), green.ravel(), blue.ravel()], axis=1)


def lookup(table: np.ndarray, exposed: np.ndarray) -> np.ndarray:
    """Exposed colours (N, 3) through a table (size^3, 3), trilinearly, as the preview's shader does."""
    size = round(len(table) ** (1 / 3))
    grid = table.reshape(size, size, size, 3)  # [blue, green, red]
    u = encode(np.asarray(exposed, dtype=np.float64)) * (size - 1)
    low = np.minimum(u.astype(int), size - 2)
    f = u - low
    out = np.zeros((len(u), 3))
    for corner in range(8):
        step = np.array([(corner >> axis) & 1 for axis in range(3)])
        index = low + step
        weight = np.prod(np.where(step, f, 1.0 - f), axis=1)
        out += weight[:, None] * grid[index[:, 2], index[:, 1], index[:, 0]]
    return out


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB OETF (IEC 61966-2-1) of values clipped to [0, 1]: Standard's curve on an sRGB display."""
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def kind_of(scene, shading) -> str:
    """Which colour management a viewport of this shading (View3DShading) shows the scene through."""
    workbench = scene.render.engine == "BLENDER_WORKBENCH"
    if shading.type == "MATERIAL":
        scene_light = shading.use_scene_lights or shading.use_scene_world
    elif shading.type == "RENDERED":
        scene_light = shading.use_scene_lights_render or shading.use_scene_world_render or workbench
    else:
        scene_light = False
    if scene_light:
        return "RENDER"
    return "LOOK" if shading.type in ("MATERIAL", "RENDERED") else "VIEW"


def exposure_scale(scene, kind: str) -> float:
    """What scene-linear values are multiplied by before the lattice: the scene's exposure, where it applies."""
    return 2.0 ** scene.view_settings.exposure if kind == "RENDER" else 1.0


def signature(scene) -> tuple:
    """What a table depends on, to tell when the scene's colour management changed (not the curves' points)."""
    view = scene.view_settings
    return (scene.display_settings.display_device, view.view_transform, view.look, view.exposure, view.gamma,
            view.use_curve_mapping, getattr(view, "use_white_balance", False),
            getattr(view, "white_balance_temperature", 0.0), getattr(view, "white_balance_tint", 0.0),
            scene.render.engine)


@contextlib.contextmanager
def _changed(changes: list[tuple[object, str, object]]):
    """Set (owner, attribute, value) in order, and put every one back in the same order on leaving
    (a view transform before its look, which depends on it)."""
    before = [(owner, name, getattr(owner, name)) for owner, name, _ in changes if hasattr(owner, name)]
    try:
        for owner, name, value in changes:
            if hasattr(owner, name):
                setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in before:
            setattr(owner, name, value)


def _kind_changes(scene, kind: str) -> list:
    """What the colour management of `kind` changes of the scene's own, as (owner, attribute, value)."""
    view = scene.view_settings
    changes = []
    if kind == "VIEW":
        changes += [(view, "view_transform", "Standard"), (view, "look", "None")]
    if kind in ("VIEW", "LOOK"):
        changes += [(view, "exposure", 0.0), (view, "gamma", 1.0), (view, "use_curve_mapping", False),
                    (view, "use_white_balance", False)]
    return changes


def through_scene(scene, colours: np.ndarray, kind: str = "RENDER") -> np.ndarray:
    """Scene-linear colours (N, 3) as the scene's colour management of `kind` shows them: display
    code values in [0, 1] (N, 3), by `save_render` of a float image to a 16-bit PNG. The scene's
    settings are as they were afterwards; the two images made are removed."""
    colours = np.asarray(colours, dtype=np.float32).reshape(-1, 3)
    width = int(np.ceil(np.sqrt(len(colours))))
    height = int(np.ceil(len(colours) / width))
    pixels = np.zeros((width * height, 4), dtype=np.float32)
    pixels[:, 3] = 1.0
    pixels[: len(colours), :3] = colours
    settings = scene.render.image_settings
    output = [(settings, "file_format", "PNG"), (settings, "color_mode", "RGB"), (settings, "color_depth", "16"),
              (settings, "color_management", "FOLLOW_SCENE"), (scene.render, "dither_intensity", 0.0)]
    image = bpy.data.images.new("Radiosity Preview Lattice", width, height, float_buffer=True, alpha=False)
    directory = tempfile.mkdtemp(prefix="radiosity-lut-")
    path = os.path.join(directory, "lattice.png")
    try:
        image.pixels.foreach_set(pixels.ravel())
        with _changed(output + _kind_changes(scene, kind)):
            image.save_render(path, scene=scene)
        return _read_png(path)[: len(colours)]
    finally:
        bpy.data.images.remove(image)
        with contextlib.suppress(OSError):
            os.remove(path)
            os.rmdir(directory)


def _read_png(path: str) -> np.ndarray:
    """A saved PNG's code values as data (no colour space decoded), (pixels, 3) float, rows from the bottom."""
    loaded = bpy.data.images.load(path, check_existing=False)
    try:
        loaded.colorspace_settings.is_data = True
        values = np.empty(len(loaded.pixels), dtype=np.float32)
        loaded.pixels.foreach_get(values)
        return values.reshape(-1, loaded.channels)[:, :3].astype(np.float64)
    finally:
        bpy.data.images.remove(loaded)


def table(scene, kind: str, size: int = SIZE) -> np.ndarray:
    """The lattice through the scene's colour management of `kind`: display code values (size^3, 3)."""
    return through_scene(scene, lattice(size) / exposure_scale(scene, kind), kind)
