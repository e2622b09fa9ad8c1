"""Scene settings of a bake and the last bake's report (bpy.types.Scene.radiosity)."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..radiosity_addon.estimates import PRESETS, SceneStats, Throughput, preset
from ..radiosity_addon.settings import BakeInputError, BakeSettings
from . import names
from .scene_io import scene_extent

_extents: dict[int, tuple] = {}  # view layer pointer -> scene_extent, until the next depsgraph update
_throughput: list[Throughput] = []  # this machine's measured speed, once read


def extent(view_layer: bpy.types.ViewLayer) -> tuple[float, float, SceneStats]:
    """Surface area, diagonal and estimate statistics of the visible meshes (scene_io.scene_extent),
    cached between depsgraph updates (the panel draws this on every redraw)."""
    key = view_layer.as_pointer()
    if key not in _extents:
        _extents[key] = scene_extent(view_layer)
    return _extents[key]


def throughput() -> Throughput:
    """This machine's measured bake speed (estimates.Throughput), kept in the extension's user folder."""
    if not _throughput:
        package = __package__.rsplit(".", 1)[0]
        try:
            folder = bpy.utils.extension_path_user(package, create=True)
        except (ValueError, AttributeError):  # not installed as an extension (scripts/bake_worker.py's own copy)
            folder = bpy.utils.user_resource("CONFIG", path="radiosity_baker", create=True)
        _throughput.append(Throughput(os.path.join(folder, "throughput.json") if folder else None))
    return _throughput[0]


@bpy.app.handlers.persistent
def _forget_extents(*_args) -> None:
    _extents.clear()


def _preset_items() -> list[tuple[str, str, str]]:
    items = [(p.key, p.label, p.description()) for p in PRESETS]
    return items + [("CUSTOM", "Custom", "Set the lightmap resolution, the point spacing and the error bound yourself")]


DEFAULT_PRESET = "MEDIUM"
PRESET_LEFT = "preset_left"  # ID property: the last preset chosen, which Custom starts from


@dataclass(frozen=True)
class Resolved:
    """What a bake would use now: the point spacing and the lightmap texel size (scene units) and
    the error bound (0: automatic)."""

    spacing: float
    texel_size: float
    threshold: float


def _quality_update(self: RadiositySettings, context: bpy.types.Context) -> None:
    # A preset's values follow the scene's size (`resolve`); Custom starts from those of the preset it
    # leaves, written as ID properties (no update callback, so Custom stays chosen).
    if self.quality != "CUSTOM":
        self[PRESET_LEFT] = self.quality
        return
    left = self.resolve(context.view_layer, cached=True, quality=self.get(PRESET_LEFT, DEFAULT_PRESET))
    self["spacing"], self["threshold"], self["resolution"] = left.spacing, left.threshold, 1.0 / left.texel_size


def _custom_update(self: RadiositySettings, _context: bpy.types.Context) -> None:
    # Editing a value by hand leaves the preset (written as an ID property: no callback).
    self["quality"] = len(PRESETS)


def _view_update(self: RadiositySettings, context: bpy.types.Context) -> None:
    from .result_io import apply_view

    apply_view(context.scene)


ERROR_BOUND_TIP = ("Stop once the light not yet bounced can add at most this share of the emitted light (the "
                   "residual bound of the solve). 0: automatic, when no texel could change by half an 8-bit display step")


class RadiositySettings(bpy.types.PropertyGroup):
    spacing: FloatProperty(
        name="Point Spacing", default=0.1, min=0.0, soft_min=0.005, soft_max=1.0, precision=3, unit="LENGTH",
        update=_custom_update,
        description="Distance between the points that carry the bounced light (the VPL or solve element spacing). "
                    "Bounced light is smooth, so this can be far coarser than the lightmap: half the spacing is "
                    "four times the points, and the solve's time grows faster still",
    )
    resolution: FloatProperty(
        name="Lightmap Resolution", default=50.0, min=0.0, soft_min=1.0, soft_max=1000.0, precision=1,
        update=_custom_update,
        description="Lightmap texels per scene unit (per metre in a metric scene), before each object's Lightmap "
                    "Scale. Direct light and shadows are traced at every texel, so this sets how sharp shadows "
                    "and contacts are: twice the resolution is four times the texels",
    )
    quality: EnumProperty(
        name="Quality", items=_preset_items(), default=DEFAULT_PRESET, update=_quality_update,
        description="Sets the lightmap resolution and the point spacing (both relative to the size of the visible "
                    "meshes) and the error bound together",
    )
    threshold: FloatProperty(
        name="Error Bound", default=0.01, min=0.0, max=0.99, precision=4, update=_custom_update,
        description=ERROR_BOUND_TIP,
    )
    # The panel's field for `threshold`, in percent as every other place shows it (the stored value
    # stays the fraction scripts and the CLI set).
    error_bound: FloatProperty(
        name="Error Bound", subtype="PERCENTAGE", min=0.0, max=99.0, soft_max=10.0, precision=2, step=1,
        get=lambda self: 100.0 * self.threshold, set=lambda self, value: setattr(self, "threshold", value / 100.0),
        description=ERROR_BOUND_TIP,
    )
    visibility: EnumProperty(
        name="Shadows",
        items=[
            ("auto", "Auto", "Trace shadow rays (visibility between points) only if the scene can shadow itself"),
            ("on", "On", "Always trace shadow rays between points"),
            ("off", "Off", "No shadows: light passes through objects (visibility off)"),
        ],
        description="Whether objects block light (occlusion, traced with shadow rays between points)",
        default="auto",
    )
    colour: EnumProperty(
        name="Colour",
        items=[
            ("auto", "Auto", "Solve red, green and blue only if some material or light is coloured"),
            ("on", "On", "Always solve red, green and blue"),
            ("off", "Off", "Grey result: solve the luminance only"),
        ],
        description="Whether light takes on the colour of what it bounces off (three channels or one)",
        default="auto",
    )
    interreflection: EnumProperty(
        name="Light Bounces",
        items=[
            ("auto", "Auto", "Bounce light between surfaces only if some surface reflects"),
            ("on", "On", "Always bounce light between surfaces"),
            ("off", "Off", "Direct light only: what emitters and lamps send, no bounces"),
        ],
        description="Whether light bounces on from the surfaces it reaches (interreflection)",
        default="auto",
    )
    unreachable: EnumProperty(
        name="Unlit Surfaces",
        items=[
            ("auto", "Auto", "Put no points on surfaces that no light can reach (they stay black)"),
            ("on", "Sample", "Put points on every surface, even those no light can reach"),
            ("off", "Skip", "Never put points on surfaces that no light can reach"),
        ],
        description="Surfaces facing away from every emitter and reflector: skipping them saves time, "
                    "they stay black either way",
        default="auto",
    )
    time_limit: FloatProperty(
        name="Time Limit", default=0.0, min=0.0, unit="TIME_ABSOLUTE",
        description="Stop after this many seconds and keep the light bounced so far (0: no limit)",
    )
    store: EnumProperty(
        name="Lightmap",
        items=[
            ("irradiance", "Light", "The light arriving at each texel (irradiance / pi); each material multiplies "
                                    "it by its own colour, so textures stay as sharp as in a render"),
            ("radiosity", "Light x Colour", "The light leaving each texel, colour and emission baked in "
                                            "(radiosity / pi), for export to engines that expect it"),
        ],
        default="irradiance",
        description="What a lightmap texel holds: the light arriving (irradiance / pi), which each material "
                    "multiplies by its own colour, or the light leaving (radiosity / pi), colour included",
    )
    save_exr: BoolProperty(
        name="Save EXR", default=False,
        description="Also save the lightmap as an OpenEXR file in a 'radiosity' folder beside the saved .blend",
    )
    cluster: StringProperty(
        name="Cluster", default="",
        description="Dask scheduler address (tcp://HOST:PORT) whose workers light the lightmap's texels, or local:N "
                    "for N worker processes on this computer; empty = this computer. Needs Dask (requirements-cluster.txt)",
    )
    view: EnumProperty(
        name="View",
        items=[
            ("BAKED", "Baked", "Show the baked lighting (the radiosity lightmap)"),
            ("DIFFUSE", "Diffuse", "Show each surface in its flat diffuse colour, unlit"),
            ("ORIGINAL", "Original", "Show the materials' own shading, as before the bake"),
        ],
        description="What the baked materials show (in Material Preview or Rendered shading)",
        default="BAKED", update=_view_update,
    )
    show_points: BoolProperty(name="Show Points", default=False,
                              description="Draw the points that sampled the light (VPLs) in the viewport, "
                                          "coloured by their brightness")

    # A bake is running (the settings are greyed out), and the last bake's report (read-only in the UI)
    is_baking: BoolProperty(default=False, options={"SKIP_SAVE"})
    last_elements: IntProperty(name="Points")
    last_texels: IntProperty(name="Texels")
    last_shots: IntProperty(name="Shots")
    last_solve: StringProperty(name="Solve")  # shots, or gathers on the factor matrix or the node links
    last_residual: FloatProperty(name="Residual")
    last_seconds: FloatProperty(name="Seconds")
    last_stop_reason: StringProperty(name="Stopped")
    last_effects: StringProperty(name="Effects")  # one decision per line
    last_skipped: StringProperty(name="Skipped")  # one line per skipped object or note
    last_not_baked: StringProperty(name="Not Baked")  # one line per renderable object without a lightmap
    last_report_json: StringProperty(name="Report JSON")

    def resolve(self, view_layer: bpy.types.ViewLayer, cached: bool = False, quality: str | None = None) -> Resolved:
        """What a bake uses: a preset's spacing and texel size follow the scene's size as it is now
        (`cached`: as of the last depsgraph update, for drawing); `quality` another preset than the
        chosen one."""
        quality = quality or self.quality
        resolution = float(self.resolution)
        texel = 1.0 / resolution if resolution > 0 else math.inf
        if quality == "CUSTOM":
            return Resolved(float(self.spacing), texel, float(self.threshold))
        chosen = preset(quality)
        diagonal = (extent(view_layer) if cached else scene_extent(view_layer))[1]
        if not diagonal > 0:
            return Resolved(float(self.spacing), texel, chosen.threshold)
        return Resolved(chosen.spacing(diagonal), chosen.texel_size(diagonal), chosen.threshold)

    def label(self, name: str) -> str:
        """The sidebar's name of a setting, for messages."""
        return self.bl_rna.properties[name].name

    def cluster_address(self) -> str:
        """The Cluster setting as the bake takes it ("" for this computer), checked (BakeInputError)."""
        from ..radiosity_addon.cluster import check_address, dask_missing

        if not self.cluster.strip():
            return ""
        try:
            address = check_address(self.cluster)
        except ValueError as error:
            raise BakeInputError(f"setting '{self.label('cluster')}': {error}") from None
        missing = dask_missing()
        if missing:
            raise BakeInputError(f"setting '{self.label('cluster')}': {missing}")
        return address

    def to_settings(self, view_layer: bpy.types.ViewLayer) -> BakeSettings:
        """The bake's settings, each checked as stored: the fields' limits bind only the sidebar, and a
        script or an ID property can hold anything (BakeInputError names the setting and the value)."""
        resolved = self.resolve(view_layer)
        spacing, threshold = resolved.spacing, resolved.threshold
        if not (math.isfinite(spacing) and spacing > 0 and math.isfinite(resolved.texel_size)):
            if self.quality != "CUSTOM":
                raise BakeInputError(f"setting '{self.label('quality')}' ({self.quality.title()}) cannot size the points: "
                                     "the visible meshes' size is not finite (an object has infinite or NaN vertices)")
            if not (math.isfinite(spacing) and spacing > 0):
                raise BakeInputError(f"setting '{self.label('spacing')}' must be a finite distance above 0, got {spacing:g}")
            raise BakeInputError(f"setting '{self.label('resolution')}' must be a finite number of texels per unit "
                                 f"above 0, got {self.resolution:g}")
        if not (math.isfinite(threshold) and 0 <= threshold < 1):
            raise BakeInputError(f"setting '{self.label('threshold')}' must be from 0 (automatic) to below 1, got {threshold:g}")
        time_limit = float(self.time_limit)
        if not (math.isfinite(time_limit) and time_limit >= 0):
            raise BakeInputError(f"setting '{self.label('time_limit')}' must be a finite number of seconds "
                                 f"(0: no limit), got {time_limit:g}")
        return BakeSettings(
            spacing=spacing,
            texel_size=resolved.texel_size,
            threshold=threshold if threshold > 0 else None,
            visibility=self.visibility,
            colour=self.colour,
            interreflection=self.interreflection,
            unreachable=self.unreachable,
            time_limit=time_limit if time_limit > 0 else None,
            store=self.store,
        )


classes = (RadiositySettings,)


def register() -> None:
    bpy.types.Scene.radiosity = bpy.props.PointerProperty(type=RadiositySettings)
    setattr(bpy.types.Object, names.OBJECT_LIGHTMAP_SCALE, FloatProperty(
        name="Lightmap Scale", default=1.0, min=0.001, soft_min=0.1, soft_max=10.0, precision=2,
        description="How many times the scene's Lightmap Resolution this object gets: more for a hero prop seen up "
                    "close, less for a far wall (its texels are the scene's texel size divided by this)"))
    bpy.app.handlers.depsgraph_update_post.append(_forget_extents)
    bpy.app.handlers.load_post.append(_forget_extents)


def unregister() -> None:
    for handlers in (bpy.app.handlers.depsgraph_update_post, bpy.app.handlers.load_post):
        if _forget_extents in handlers:
            handlers.remove(_forget_extents)
    _extents.clear()
    _throughput.clear()
    delattr(bpy.types.Object, names.OBJECT_LIGHTMAP_SCALE)
    del bpy.types.Scene.radiosity
