"""Scene settings of a bake and the last bake's report (bpy.types.Scene.radiosity)."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..radiosity_addon.estimates import PRESETS, preset
from ..radiosity_addon.settings import BakeSettings
from .scene_io import scene_extent

_extents: dict[int, tuple[float, float]] = {}  # view layer pointer -> (area, diagonal), until the next depsgraph update


def extent(view_layer: bpy.types.ViewLayer) -> tuple[float, float]:
    """Surface area and diagonal of the visible meshes, cached between depsgraph updates (the panel
    draws this on every redraw)."""
    key = view_layer.as_pointer()
    if key not in _extents:
        _extents[key] = scene_extent(view_layer)
    return _extents[key]


@bpy.app.handlers.persistent
def _forget_extents(*_args) -> None:
    _extents.clear()


def _preset_items() -> list[tuple[str, str, str]]:
    items = [(p.key, p.label, p.description()) for p in PRESETS]
    return items + [("CUSTOM", "Custom", "Keep the spacing and threshold set below")]


def _quality_update(self: "RadiositySettings", context: bpy.types.Context) -> None:
    # Picking a preset shows its values in the (then editable) fields; the bake itself recomputes
    # the spacing from the scene as it is then (`to_settings`).
    if self.quality != "CUSTOM":
        # Written as ID properties: no update callback, so the preset stays chosen.
        self["spacing"], self["threshold"] = self.effective_spacing_and_threshold(context.view_layer, cached=True)


def _custom_update(self: "RadiositySettings", _context: bpy.types.Context) -> None:
    # Editing spacing or threshold by hand leaves the preset (written as an ID property: no callback).
    self["quality"] = len(PRESETS)


def _view_update(self: "RadiositySettings", context: bpy.types.Context) -> None:
    from .result_io import apply_view

    apply_view(context.scene)


class RadiositySettings(bpy.types.PropertyGroup):
    spacing: FloatProperty(
        name="Spacing", default=0.1, min=0.0, soft_min=0.005, soft_max=1.0, precision=3, unit="LENGTH",
        update=_custom_update,
        description="Distance between radiosity points (one lightmap texel) in scene units; smaller is finer and slower",
    )
    quality: EnumProperty(
        name="Quality", items=_preset_items(), default="MEDIUM", update=_quality_update,
        description="Sets spacing (relative to the size of the visible meshes) and threshold together",
    )
    threshold: FloatProperty(
        name="Threshold", default=0.01, min=0.0, max=0.99, precision=4, update=_custom_update,
        description="Stop when what the unshot light can still add falls below this fraction of the emitted "
                    "light (0: automatic, from the 8-bit display step)",
    )
    visibility: EnumProperty(
        name="Visibility",
        items=[
            ("auto", "Auto", "Trace shadow rays only if the scene can occlude itself"),
            ("on", "On", "Always trace shadow rays between points"),
            ("off", "Off", "Never trace: light passes through objects (the seed's exercise 1)"),
        ],
        default="auto",
    )
    colour: EnumProperty(
        name="Colour",
        items=[
            ("auto", "Auto", "Solve three channels only if some reflectance or emission is coloured"),
            ("on", "On", "Always solve red, green and blue"),
            ("off", "Off", "Solve the luminance only (grey result)"),
        ],
        default="auto",
    )
    interreflection: EnumProperty(
        name="Bounces",
        items=[
            ("auto", "Auto", "Shoot reflected light on only if some surface reflects"),
            ("on", "On", "Always shoot reflected light on"),
            ("off", "Off", "Direct light from emitters only"),
        ],
        default="auto",
    )
    unreachable: EnumProperty(
        name="Unlit Surfaces",
        items=[
            ("auto", "Auto", "Leave surfaces that no light can reach unsampled (they stay black)"),
            ("on", "Sample", "Sample every surface, even those no light can reach"),
            ("off", "Skip", "Always leave surfaces that no light can reach unsampled"),
        ],
        default="auto",
    )
    time_limit: FloatProperty(
        name="Time Limit", default=0.0, min=0.0, unit="TIME_ABSOLUTE",
        description="Stop shooting after this many seconds (0: no limit)",
    )
    store: EnumProperty(
        name="Lightmap Holds",
        items=[
            ("irradiance", "Light", "The light arriving at each texel (irradiance / pi); each material multiplies "
                                    "it by its own colour, so textures stay as sharp as in a render"),
            ("radiosity", "Light x Colour", "The light leaving each texel, colour and emission baked in "
                                            "(radiosity / pi), for export to engines that expect it"),
        ],
        default="irradiance",
    )
    save_exr: BoolProperty(
        name="Save EXR", default=False,
        description="Also save the lightmap as an OpenEXR file in a 'radiosity' folder beside the saved .blend",
    )
    view: EnumProperty(
        name="View",
        items=[
            ("BAKED", "Baked", "Show the baked radiosity textures"),
            ("DIFFUSE", "Diffuse", "Show surfaces in their flat diffuse colour"),
            ("ORIGINAL", "Original", "Show the materials' original shading"),
        ],
        default="BAKED", update=_view_update,
    )
    show_points: BoolProperty(name="Show Points", default=False,
                              description="Draw the radiosity points in the viewport, coloured by radiosity")

    # Progress and the last bake's report (read-only in the UI)
    is_baking: BoolProperty(default=False, options={"SKIP_SAVE"})
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype="FACTOR", options={"SKIP_SAVE"})
    progress_text: StringProperty(default="", options={"SKIP_SAVE"})
    last_vpls: IntProperty(name="Points")
    last_shots: IntProperty(name="Shots")
    last_solve: StringProperty(name="Solve")  # shots, or gathers on the factor matrix or the cluster links
    last_residual: FloatProperty(name="Residual")
    last_seconds: FloatProperty(name="Seconds")
    last_stop_reason: StringProperty(name="Stopped")
    last_effects: StringProperty(name="Effects")  # one decision per line
    last_skipped: StringProperty(name="Skipped")  # one line per skipped object or note
    last_not_baked: StringProperty(name="Not Baked")  # one line per renderable object without a lightmap
    last_report_json: StringProperty(name="Report JSON")

    def effective_spacing_and_threshold(self, view_layer: bpy.types.ViewLayer, cached: bool = False) -> tuple[float, float]:
        """What a bake uses: a preset's spacing follows the scene's size as it is now (`cached`: as
        of the last depsgraph update, for drawing)."""
        if self.quality == "CUSTOM":
            return float(self.spacing), float(self.threshold)
        chosen = preset(self.quality)
        diagonal = (extent(view_layer) if cached else scene_extent(view_layer))[1]
        return (chosen.spacing(diagonal) if diagonal > 0 else float(self.spacing)), chosen.threshold

    def to_settings(self, view_layer: bpy.types.ViewLayer) -> BakeSettings:
        spacing, threshold = self.effective_spacing_and_threshold(view_layer)
        return BakeSettings(
            spacing=spacing,
            threshold=threshold if threshold > 0 else None,
            visibility=self.visibility,
            colour=self.colour,
            interreflection=self.interreflection,
            unreachable=self.unreachable,
            time_limit=float(self.time_limit) if self.time_limit > 0 else None,
            store=self.store,
        )


classes = (RadiositySettings,)


def register() -> None:
    bpy.types.Scene.radiosity = bpy.props.PointerProperty(type=RadiositySettings)
    bpy.app.handlers.depsgraph_update_post.append(_forget_extents)
    bpy.app.handlers.load_post.append(_forget_extents)


def unregister() -> None:
    for handlers in (bpy.app.handlers.depsgraph_update_post, bpy.app.handlers.load_post):
        if _forget_extents in handlers:
            handlers.remove(_forget_extents)
    _extents.clear()
    del bpy.types.Scene.radiosity
