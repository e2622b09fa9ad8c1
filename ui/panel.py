"""The "Radiosity" sidebar tab: settings, Bake / Cancel / Clear, progress, views and the last report.

Every line fits the default sidebar width (tests/blender/test_panel.py measures them): labels are
short and in the artist's words, the term of art and anything longer is in the tooltips, and the
few free-text lines (why an effect was skipped, what was left out) are wrapped to LINE_CHARS.
"""
from __future__ import annotations

import json
import textwrap

import bpy

from ..operators import names, views
from ..operators.bake import bakes
from ..operators.properties import extent, throughput
from ..operators.scene_items import CARRIES_LIGHTMAP
from ..radiosity_addon.estimates import duration_range, estimate_counts

# Characters per wrapped line of free text in the default sidebar (at most the limit the panel
# test derives from the sidebar's width and Blender's font size).
LINE_CHARS = 32
# The left share of a label / value row, as Blender's own property split draws it.
SPLIT_FACTOR = 0.4

# Effect names of the report (radiosity_addon.transport.effects) in the panel's words.
EFFECT_LABELS = {
    "occlusion": "Shadows",
    "colour": "Colour",
    "interreflection": "Light Bounces",
    "unreachable surfaces": "Unlit Surfaces",
    "convergence": "Stop Rule",
    "lamps": "Lamps",
    "sky": "Sky",
    "textures": "Textures",
}
# How the solve ran (BakeReport.solve_method), in the panel's words.
SOLVER_LABELS = {"accelerated": "full matrix", "hierarchical": "hierarchical", "southwell": "shooting"}
# Terms of art in the report's free text (effect reasons, notes) and the panel's words for them.
ARTIST_WORDS = (("VPLs", "points"), ("VPL", "point"), ("unshot light", "light not yet bounced"), ("residual", "error bound"),
                ("diffuse albedo", "diffuse colour"), ("patches", "faces"), ("patch", "face"))


def _length(context: bpy.types.Context, value: float) -> str:
    """A length in the scene's units, as Blender writes them (3 significant digits)."""
    units = context.scene.unit_settings
    if units.system == "NONE":
        return f"{value:.3g}"
    return bpy.utils.units.to_string(units.system, "LENGTH", value * units.scale_length, precision=3)


def _density(context: bpy.types.Context, texels_per_unit: float) -> str:
    """Texels per length, as an artist reads it: "40 per m" in a metric scene, else per unit."""
    units = context.scene.unit_settings
    if units.system == "METRIC":
        return f"{texels_per_unit / units.scale_length:.3g} per m"
    if units.system == "IMPERIAL":
        return f"{texels_per_unit / units.scale_length * 0.3048:.3g} per ft"
    return f"{texels_per_unit:.3g} per unit"


def _share(fraction: float) -> str:
    """A fraction of the emitted light, in percent as the Error Bound field shows it (its tooltip says of what)."""
    return f"{100 * fraction:.2g}%"


def _pair(layout: bpy.types.UILayout, label: str, value: str) -> None:
    """One row: a right-aligned label and its value, the way a property-split row looks, so a
    label and its value always stay together."""
    split = layout.split(factor=SPLIT_FACTOR)
    left = split.row()
    left.alignment = "RIGHT"
    left.label(text=label)
    split.label(text=value)


def _wrapped(layout: bpy.types.UILayout, text: str, icon: str = "NONE") -> None:
    """Free text in lines of at most LINE_CHARS characters (the first one with the icon)."""
    column = layout.column(align=True)
    for number, line in enumerate(textwrap.wrap(text, LINE_CHARS) or [""]):
        column.label(text=line, icon=icon if number == 0 else "BLANK1" if icon != "NONE" else "NONE")


def _report(props) -> dict:
    return json.loads(props.last_report_json) if props.last_report_json else {}


def _artist_words(text: str) -> str:
    for term, words in ARTIST_WORDS:
        text = text.replace(term, words)
    return text


def _stop_words(reason: str) -> str:
    """The report's stop reason, in two or three words: "converged", "time limit", "shot cap"."""
    return reason.split(":")[0].split(" (")[0].removeprefix("stopped by the ")


def draw_not_baked(layout: bpy.types.UILayout, props) -> None:
    """The last bake's renderable objects that got no lightmap, one line each with why (lighting
    only: they lit and shadowed the others; excluded: they took no part)."""
    lines = props.last_not_baked.splitlines()
    if not lines:
        return
    box = layout.box()
    box.label(text="Not baked", icon="OBJECT_DATA")
    for line in lines:
        _wrapped(box, line)


class SidebarPanel:
    """Where every panel of the tab lives: the 3D viewport's sidebar (N), tab "Radiosity"."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Radiosity"


class RADIOSITY_PT_bake(SidebarPanel, bpy.types.Panel):
    bl_label = "Radiosity Bake"
    bl_idname = "RADIOSITY_PT_bake"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        props = getattr(context.scene, names.SCENE_PROPERTY)
        layout.use_property_split = True
        layout.use_property_decorate = False
        column = layout.column()
        column.enabled = not props.is_baking
        column.prop(props, "quality")
        resolved = props.resolve(context.view_layer, cached=True)
        if props.quality == "CUSTOM":
            column.prop(props, "resolution", text="Resolution")
            column.prop(props, "spacing")
            column.prop(props, "error_bound")
        else:  # a preset's values follow the scene's size: show what a bake would use now
            values = column.column(align=True)
            values.enabled = False
            _pair(values, "Resolution", _density(context, 1.0 / resolved.texel_size))
            _pair(values, "Point Spacing", _length(context, resolved.spacing))
            _pair(values, "Error Bound", _share(resolved.threshold) if resolved.threshold > 0 else "automatic")
        column.prop(props, "time_limit")
        active = context.object
        if active is not None and active.type in CARRIES_LIGHTMAP:
            column.prop(active, names.OBJECT_LIGHTMAP_SCALE, text="Object Scale")

        job = bakes.running
        if job is not None:
            bar, left = job.words()
            layout.progress(factor=job.latest.fraction if job.latest is not None else 0.0, type="BAR", text=bar)
            _pair(layout.column(align=True), "Time Left", left)
            layout.operator(names.CANCEL, icon="CANCEL")
            return
        area, _, stats = extent(context.view_layer)
        if area > 0:
            counts = estimate_counts(stats, resolved.spacing, resolved.texel_size)
            estimate = layout.column(align=True)
            _pair(estimate, "Texels", f"about {counts.texels or counts.elements:,}")
            _pair(estimate, "Points", f"about {counts.elements:,}")
            _pair(estimate, "Time", duration_range(*throughput().seconds(counts)))
        else:
            layout.label(text="No visible mesh to bake", icon="INFO")
        row = layout.row(align=True)
        row.scale_y = 1.4
        row.operator(names.BAKE, icon="RENDER_STILL")
        row.operator(names.CLEAR, icon="TRASH", text="")


class SettingsSubPanel(SidebarPanel):
    """A closed sub-panel of the bake's settings `settings`, locked while a bake runs."""

    bl_parent_id = "RADIOSITY_PT_bake"
    bl_options = {"DEFAULT_CLOSED"}
    settings: tuple[str, ...] = ()

    def draw(self, context: bpy.types.Context) -> None:
        props = getattr(context.scene, names.SCENE_PROPERTY)
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        column = layout.column()
        column.enabled = not props.is_baking
        for name in self.settings:
            column.prop(props, name)


class RADIOSITY_PT_options(SettingsSubPanel, bpy.types.Panel):
    bl_label = "Options"
    bl_idname = "RADIOSITY_PT_options"
    bl_description = "What the bake simulates (Auto decides from the scene) and what it saves"
    settings = ("visibility", "colour", "interreflection", "unreachable", "store", "save_exr")


class RADIOSITY_PT_advanced(SettingsSubPanel, bpy.types.Panel):
    bl_label = "Advanced"
    bl_idname = "RADIOSITY_PT_advanced"
    bl_description = "Where the bake runs: this computer, or a Dask cluster"
    settings = ("cluster",)


class RADIOSITY_PT_view(SidebarPanel, bpy.types.Panel):
    bl_label = "View"
    bl_idname = "RADIOSITY_PT_view"
    bl_parent_id = "RADIOSITY_PT_bake"

    def draw(self, context: bpy.types.Context) -> None:
        props = getattr(context.scene, names.SCENE_PROPERTY)
        layout = self.layout
        layout.enabled = views.has_bake(context.scene)
        layout.row().prop(props, "view", expand=True)
        points = layout.row()
        points.enabled = views.has_points(context.scene)
        points.operator(names.TOGGLE_POINTS, icon="POINTCLOUD_DATA" if props.show_points else "DOT",
                        depress=props.show_points, text="Show Points")
        shading = getattr(getattr(context, "space_data", None), "shading", None)
        if props.view != "ORIGINAL" and (shading is None or shading.type in {"SOLID", "WIREFRAME"}):
            layout.label(text="Switch to Material Preview", icon="INFO")


class RADIOSITY_PT_report(SidebarPanel, bpy.types.Panel):
    bl_label = "Last Bake"
    bl_idname = "RADIOSITY_PT_report"
    bl_parent_id = "RADIOSITY_PT_bake"

    def draw(self, context: bpy.types.Context) -> None:
        props = getattr(context.scene, names.SCENE_PROPERTY)
        layout = self.layout
        if not views.has_bake(context.scene):
            layout.label(text="No bake yet")
            return
        column = layout.column(align=True)
        _pair(column, "Texels", f"{props.last_texels:,}")
        _pair(column, "Points", f"{props.last_elements:,}")
        _pair(column, "Time", f"{props.last_seconds:.1f} s")
        # The residual is a bound: what the light still unshot can add, over all emitted light
        # (U rho_max / (1 - rho_max) / E), so the baked light is short of the converged one by at most this.
        _pair(column, "Error Bound", _share(props.last_residual))
        _pair(column, "Stopped", _stop_words(props.last_stop_reason))
        draw_not_baked(layout, props)
        left_out = set(_report(props).get("skipped", []))  # what was left out; the notes are Details'
        for line in props.last_skipped.splitlines():
            if line in left_out:
                _wrapped(layout, _artist_words(line), icon="INFO")


class RADIOSITY_PT_report_details(SidebarPanel, bpy.types.Panel):
    bl_label = "Details"
    bl_idname = "RADIOSITY_PT_report_details"
    bl_parent_id = "RADIOSITY_PT_report"
    bl_options = {"DEFAULT_CLOSED"}
    bl_description = ("How the last bake solved (full matrix: GMRES on the dense factor matrix; hierarchical: GMRES "
                      "on hierarchy links; shooting: progressive shooting; a pass is one gather over every point) and what "
                      "it simulated, with why")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return views.has_bake(context.scene)

    def draw(self, context: bpy.types.Context) -> None:
        report = _report(getattr(context.scene, names.SCENE_PROPERTY))
        layout = self.layout
        column = layout.column(align=True)
        method = report.get("solve_method", "")
        _pair(column, "Solver", SOLVER_LABELS.get(method, method))
        _pair(column, "Passes" if method != "southwell" else "Shots",
              f"{report.get('gathers', 0) if method != 'southwell' else report.get('shots', 0):,}")
        for effect in report.get("effects", []):
            layout.separator()
            state = ("on" if effect["enabled"] else "off") + (" (forced)" if effect.get("forced") else " (auto)")
            _pair(layout, EFFECT_LABELS.get(effect["name"], effect["name"].title()), state)
            _wrapped(layout, _artist_words(effect["reason"]))
        if report.get("notes"):
            layout.separator()
        for note in report.get("notes", []):
            _wrapped(layout, _artist_words(note), icon="INFO")


class RADIOSITY_PT_object(bpy.types.Panel):
    """Object properties: the object's Lightmap Scale."""

    bl_label = "Radiosity Lightmap"
    bl_idname = "RADIOSITY_PT_object"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.object is not None and context.object.type in CARRIES_LIGHTMAP

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(context.object, names.OBJECT_LIGHTMAP_SCALE)


classes = (RADIOSITY_PT_bake, RADIOSITY_PT_options, RADIOSITY_PT_advanced, RADIOSITY_PT_view, RADIOSITY_PT_report, RADIOSITY_PT_report_details,
           RADIOSITY_PT_object)
