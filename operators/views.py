"""The seed's three views: flat diffuse colour, radiosity points, baked textures.

Diffuse / baked / original shading is a switch in each baked material (see result_io.apply_view). The
points are drawn by a viewport draw handler (never in background mode) from the last bake's elements,
kept in memory per scene.
"""
from __future__ import annotations

import bpy
import numpy as np
from bpy.props import EnumProperty

from . import names, preview

_points: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # scene name -> (positions, RGBA colours)
_handle = None
_batch_cache: dict[str, object] = {}

# The points' exposure: this percentile of the reflecting points' brightness shows as white.
WHITE_PERCENTILE = 95.0
DISPLAY_GAMMA = 2.2
# Each point is a dot of POINT_PX in its colour inside a dark ring RING_PX wide, so that it shows on a
# surface lit as brightly as itself; both are drawn POINT_NUDGE of the way towards the eye
# (preview.towards_eye), or the surface they lie on would hide them: a point sprite has the depth of
# its centre, so on a wall seen at a grazing angle the wall is nearer than half the sprite unless the
# nudge covers the wall's depth across the sprite.
POINT_NUDGE = 1e-2
POINT_PX = 5.0
RING_PX = 1.0
RING_COLOUR = (0.0, 0.0, 0.0, 1.0)


def has_bake(scene: bpy.types.Scene) -> bool:
    """The scene holds a bake (its report is there; Clear removes both)."""
    return bool(getattr(scene, names.SCENE_PROPERTY).last_report_json)


def has_points(scene: bpy.types.Scene) -> bool:
    """The last bake's points are in memory (they are kept for this session only)."""
    return scene.name in _points


def point_colours(radiosity: np.ndarray, reflecting: np.ndarray) -> np.ndarray:
    """(N, 4) float32 display colours of N points from their (N, 3) radiosity: radiance scaled so
    that the WHITE_PERCENTILE of the reflecting points' brightness (largest channel) is white, then
    the display gamma. Emitters, far brighter than anything they light, clip to white instead of
    setting the exposure (they would leave the walls' points near black). `reflecting` marks the
    points that count (all of them if none does)."""
    radiance = np.nan_to_num(np.asarray(radiosity, dtype=np.float64).reshape(-1, 3) / np.pi, nan=0.0, posinf=0.0)
    brightness = radiance.max(axis=1)
    counted = brightness[reflecting] if np.any(reflecting) else brightness
    scale = float(np.percentile(counted, WHITE_PERCENTILE)) if len(counted) else 0.0
    if not scale > 0:
        scale = max(float(brightness.max(initial=0.0)), 1e-12)
    display = np.clip(radiance / scale, 0.0, 1.0) ** (1 / DISPLAY_GAMMA)
    return np.concatenate([display, np.ones((len(display), 1))], axis=1).astype(np.float32)


def store_points(scene: bpy.types.Scene, result, model=None) -> None:
    """Keep the elements of a bake (or forget them with result None) for the point view. `model` is the
    engine scene that was baked: points of surfaces that emit on every patch (light panels) do not
    set the exposure."""
    _batch_cache.pop(scene.name, None)
    if result is None or result.element_positions is None or len(result.element_positions) == 0:
        _points.pop(scene.name, None)
        return
    surface = np.asarray(result.element_surface)
    emitting = np.array([bool(np.all(np.any(s.emission > 0, axis=1))) for s in model.surfaces] if model else [], dtype=bool)
    reflecting = ~emitting[surface] if len(emitting) else np.ones(len(surface), dtype=bool)
    colours = point_colours(result.element_radiosity, reflecting)
    _points[scene.name] = (np.asarray(result.element_positions, dtype=np.float32).reshape(-1, 3), colours)


def _point_shader(kind: str):
    """Blender's built-in shader for round points of this kind, or, where there is none (4.3 has
    none), its plain one, which draws square points."""
    import gpu

    try:
        return gpu.shader.from_builtin(f"POINT_{kind}")
    except ValueError:
        return gpu.shader.from_builtin(kind)


def _draw() -> None:
    context = bpy.context
    scene = context.scene
    props = getattr(scene, names.SCENE_PROPERTY, None)
    if props is None or not props.show_points or scene.name not in _points:
        return
    import gpu
    from gpu_extras.batch import batch_for_shader

    coloured, dark = _point_shader("FLAT_COLOR"), _point_shader("UNIFORM_COLOR")
    batches = _batch_cache.get(scene.name)
    if batches is None:
        positions, colours = _points[scene.name]
        batches = _batch_cache[scene.name] = (batch_for_shader(dark, "POINTS", {"pos": positions}),
                                              batch_for_shader(coloured, "POINTS", {"pos": positions, "color": colours}))
    ring, dots = batches
    gpu.state.depth_test_set("LESS_EQUAL")
    with gpu.matrix.push_pop():
        gpu.matrix.load_matrix(preview.towards_eye(POINT_NUDGE) @ gpu.matrix.get_model_view_matrix())
        gpu.state.point_size_set(POINT_PX + 2 * RING_PX)
        dark.uniform_float("color", RING_COLOUR)
        ring.draw(dark)
        gpu.state.point_size_set(POINT_PX)
        dots.draw(coloured)
    gpu.state.point_size_set(1.0)
    gpu.state.depth_test_set("NONE")


class RADIOSITY_OT_set_view(bpy.types.Operator):
    """Show the baked lighting, the flat diffuse colours or the materials' own shading"""

    bl_idname = names.SET_VIEW
    bl_label = "Radiosity View"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(items=[("BAKED", "Baked", ""), ("DIFFUSE", "Diffuse", ""), ("ORIGINAL", "Original", "")])

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.scene is not None and has_bake(context.scene)

    def execute(self, context: bpy.types.Context) -> set[str]:
        getattr(context.scene, names.SCENE_PROPERTY).view = self.mode  # its update sets the switches
        return {"FINISHED"}


class RADIOSITY_OT_toggle_points(bpy.types.Operator):
    """Draw the points that sampled the light (VPLs, the solve elements) in the viewport, coloured by their brightness"""

    bl_idname = names.TOGGLE_POINTS
    bl_label = "Show Radiosity Points"

    def execute(self, context: bpy.types.Context) -> set[str]:
        props = getattr(context.scene, names.SCENE_PROPERTY)
        props.show_points = not props.show_points
        if props.show_points and context.scene.name not in _points:
            self.report({"WARNING"}, "No radiosity points yet: bake first (points are kept for this session)")
        for area in context.screen.areas if context.screen else []:
            if area.type == "VIEW_3D":
                area.tag_redraw()
        return {"FINISHED"}


classes = (RADIOSITY_OT_set_view, RADIOSITY_OT_toggle_points)


def register() -> None:
    global _handle
    if not bpy.app.background and _handle is None:
        _handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), "WINDOW", "POST_VIEW")


def unregister() -> None:
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    _points.clear()
    _batch_cache.clear()
