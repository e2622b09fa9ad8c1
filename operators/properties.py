"""Scene settings of a bake and the last bake's report (bpy.types.Scene.radiosity)."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..radiosity_addon.settings import BakeSettings

# Quality presets: (spacing in scene units, threshold on the residual bound). Suited to scenes of a few units.
QUALITY_PRESETS = {
    "DRAFT": (0.2, 0.05),
    "MEDIUM": (0.1, 0.01),
    "HIGH": (0.05, 0.003),
    "REFERENCE": (0.025, 0.0005),
}


def _quality_update(self: "RadiositySettings", _context: bpy.types.Context) -> None:
    if self.quality in QUALITY_PRESETS:
        self.spacing, self.threshold = QUALITY_PRESETS[self.quality]


def _view_update(self: "RadiositySettings", context: bpy.types.Context) -> None:
    from .result_io import apply_view

    apply_view(context.scene)


class RadiositySettings(bpy.types.PropertyGroup):
    spacing: FloatProperty(
        name="Spacing", default=0.1, min=0.0, soft_min=0.005, soft_max=1.0, precision=3, unit="LENGTH",
        description="Distance between radiosity points (one lightmap texel) in scene units; smaller is finer and slower",
    )
    quality: EnumProperty(
        name="Quality",
        items=[
            ("DRAFT", "Draft", "Spacing 0.2, stop at 5% residual: seconds, blotchy"),
            ("MEDIUM", "Medium", "Spacing 0.1, stop at 1% residual"),
            ("HIGH", "High", "Spacing 0.05, stop at 0.3% residual"),
            ("REFERENCE", "Reference", "Spacing 0.025, stop at 0.05% residual: slow, for comparisons"),
            ("CUSTOM", "Custom", "Keep the spacing and threshold set below"),
        ],
        default="MEDIUM", update=_quality_update,
        description="Sets spacing and threshold together",
    )
    threshold: FloatProperty(
        name="Threshold", default=0.01, min=0.0, max=0.99, precision=4,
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
    last_residual: FloatProperty(name="Residual")
    last_seconds: FloatProperty(name="Seconds")
    last_stop_reason: StringProperty(name="Stopped")
    last_effects: StringProperty(name="Effects")  # one decision per line
    last_skipped: StringProperty(name="Skipped")  # one line per skipped object or note
    last_report_json: StringProperty(name="Report JSON")

    def to_settings(self) -> BakeSettings:
        return BakeSettings(
            spacing=float(self.spacing),
            threshold=float(self.threshold) if self.threshold > 0 else None,
            visibility=self.visibility,
            colour=self.colour,
            interreflection=self.interreflection,
            unreachable=self.unreachable,
            time_limit=float(self.time_limit) if self.time_limit > 0 else None,
        )


classes = (RadiositySettings,)


def register() -> None:
    bpy.types.Scene.radiosity = bpy.props.PointerProperty(type=RadiositySettings)


def unregister() -> None:
    del bpy.types.Scene.radiosity
