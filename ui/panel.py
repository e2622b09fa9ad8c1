"""The "Radiosity" sidebar tab: settings, Bake / Cancel / Clear, progress, views and the last report."""
from __future__ import annotations

import bpy

from ..operators import names
from ..operators.bake import BakeJob
from ..operators.properties import extent
from ..radiosity_addon.estimates import estimate_seconds, estimate_vpl_count


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"about {max(seconds, 1):.0f} s"
    if seconds < 3600:
        return f"about {seconds / 60:.0f} min"
    return f"about {seconds / 3600:.1f} h"


def draw_not_baked(layout: bpy.types.UILayout, props) -> None:
    """The last bake's renderable objects that got no lightmap, one line each with why (lighting
    only: they lit and shadowed the others; excluded: they took no part)."""
    lines = props.last_not_baked.splitlines()
    if not lines:
        return
    box = layout.box()
    box.label(text="Not baked", icon="OBJECT_DATA")
    for line in lines:
        box.label(text=line)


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
        spacing, threshold = props.effective_spacing_and_threshold(context.view_layer, cached=True)
        if props.quality == "CUSTOM":
            column.prop(props, "spacing")
            column.prop(props, "threshold")
        else:  # a preset's spacing follows the scene's size: show what a bake would use now
            row = column.row()
            row.enabled = False
            row.label(text=f"Spacing {spacing:.3g}, threshold {threshold:g}")
        column.prop(props, "visibility")
        column.prop(props, "colour")
        column.prop(props, "interreflection")
        column.prop(props, "unreachable")
        column.prop(props, "store")
        column.prop(props, "time_limit")
        column.prop(props, "save_exr")

        if BakeJob.current is not None:
            layout.progress(factor=props.progress, type="BAR", text=props.progress_text or "Baking...")
            layout.operator(names.CANCEL, icon="CANCEL")
        else:
            area = extent(context.view_layer)[0]
            if area > 0:
                points = estimate_vpl_count(area, spacing)
                layout.label(text=f"Estimate: {points:,} points, {_duration(estimate_seconds(points))}", icon="TIME")
            else:
                layout.label(text="No visible mesh to bake", icon="INFO")
            row = layout.row(align=True)
            row.scale_y = 1.4
            row.operator(names.BAKE, icon="RENDER_STILL")
            row.operator(names.CLEAR, icon="TRASH", text="")


class RADIOSITY_PT_view(SidebarPanel, bpy.types.Panel):
    bl_label = "View"
    bl_idname = "RADIOSITY_PT_view"
    bl_parent_id = "RADIOSITY_PT_bake"

    def draw(self, context: bpy.types.Context) -> None:
        props = getattr(context.scene, names.SCENE_PROPERTY)
        layout = self.layout
        layout.row().prop(props, "view", expand=True)
        layout.operator(names.TOGGLE_POINTS, icon="POINTCLOUD_DATA" if props.show_points else "DOT",
                        depress=props.show_points, text="Points")
        if props.view != "ORIGINAL":
            layout.label(text="Use Material Preview or Rendered shading", icon="INFO")


class RADIOSITY_PT_report(SidebarPanel, bpy.types.Panel):
    bl_label = "Last Bake"
    bl_idname = "RADIOSITY_PT_report"
    bl_parent_id = "RADIOSITY_PT_bake"

    def draw(self, context: bpy.types.Context) -> None:
        props = getattr(context.scene, names.SCENE_PROPERTY)
        layout = self.layout
        if not props.last_report_json:
            layout.label(text="No bake yet")
            return
        grid = layout.grid_flow(columns=2, even_columns=True)
        grid.label(text="Points")
        grid.label(text=str(props.last_vpls))
        grid.label(text="Solve")
        grid.label(text=props.last_solve)
        # The residual is a bound: what the light still unshot can add, over all emitted light
        # (U rho_max / (1 - rho_max) / E), so the baked light is short of the converged one by at most this.
        grid.label(text="Error Bound")
        grid.label(text=f"{100 * props.last_residual:.3g} % of light")
        grid.label(text="Seconds")
        grid.label(text=f"{props.last_seconds:.2f}")
        if props.last_stop_reason:
            layout.label(text=f"Stopped: {props.last_stop_reason}")
        box = layout.box()
        for line in props.last_effects.splitlines():
            box.label(text=line)
        draw_not_baked(layout, props)
        for line in props.last_skipped.splitlines():
            layout.label(text=line, icon="INFO")


classes = (RADIOSITY_PT_bake, RADIOSITY_PT_view, RADIOSITY_PT_report)
