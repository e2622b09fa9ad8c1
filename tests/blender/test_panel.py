"""The sidebar panels, drawn into a recording layout: every visible string fits the default sidebar,
labels are in the artist's words (the term of art in the tooltip), Last Bake keeps each label with its
value, the View buttons wait for a bake, a new bake shows Baked, and the Points view is exposed so
the walls' points are visible.

How wide a string may be. Blender's default 3D-viewport sidebar is about SIDEBAR_PX = 250 px wide at
UI scale 1. Its category tab strip takes one widget unit (TAB_STRIP_PX = 20 px) and the panel's
margins about 5 px a side, which leaves CONTENT_PX = 220 px for a panel's layout. Text is Blender's
default UI font (Inter) at its default 11 points, 11 px at UI scale 1 (Blender's 72-dpi base);
`blf` measures it here. A label's text area is its slot less an icon (one widget unit) if it has one
and TEXT_PADDING_PX of padding; a property-split row gives its label SPLIT_FACTOR of the width
(Blender's own 0.4) and its value the rest, a dropdown less its arrow (one widget unit); a row
shares its width among its items (icon-only buttons take one widget unit and padding); a box
takes BOX_PADDING_PX. The character limit of a slot is its text width over the font's mean
advance on English text (about 5.5 px, measured with blf), and each string must also fit its slot
in pixels as blf measures it (which catches strings of wide glyphs).

Calibration: in a real Blender 4.3 sidebar at its default width, the hint "Use Material Preview or
Rendered shading" (40 characters, with an icon, full width) showed as "Use Material Preview or
Rendered s..." (its first 34 characters): the model must let those 34 characters fit and not the 40
(`test_the_width_model_matches_the_real_sidebar`).
"""
from __future__ import annotations

import math
import time

import bpy
import blf  # after bpy: the bpy module provides it
import numpy as np

from lightmap_probe import our_nodes
from scripts.demo_scene import build_demo_scene, principled_material

SIDEBAR_PX = 250
TAB_STRIP_PX = 20
CONTENT_PX = SIDEBAR_PX - TAB_STRIP_PX - 2 * 5
WIDGET_UNIT_PX = 20  # an icon, a dropdown arrow, an icon-only button at UI scale 1
TEXT_PADDING_PX = 8
BOX_PADDING_PX = 10
SPLIT_FACTOR = 0.4
FONT_PX = 11
ENGLISH = "Use Material Preview or Rendered shading; the quick brown fox jumps over the lazy dog"

# Terms of art that belong in tooltips, never on the panel.
JARGON = ("VPL", "gather", "factor matrix", "residual", "GMRES", "Southwell", "form factor", "unshot", "radiosity point",
          "albedo", "patch")

PANEL_IDS = ("RADIOSITY_PT_bake", "RADIOSITY_PT_options", "RADIOSITY_PT_advanced", "RADIOSITY_PT_view", "RADIOSITY_PT_report",
             "RADIOSITY_PT_report_details")


def text_px(text: str) -> float:
    blf.size(0, FONT_PX)
    return blf.dimensions(0, text)[0]


def char_px() -> float:
    return text_px(ENGLISH) / len(ENGLISH)


# ---------------------------------------------------------------- the recording layout


class Item:
    """One button of the recorded layout: the strings it shows and where they must fit."""

    def __init__(self, kind: str, owner: FakeLayout, **what) -> None:
        self.kind, self.owner, self.what = kind, owner, what
        self.slots: list[tuple[str, float]] = []  # (visible string, text width available in px)


class OperatorProperties:
    """What `layout.operator` returns: takes the operator's properties as attributes."""


class FakeLayout:
    """Stands in for bpy.types.UILayout (there is no window in background mode). Records the layout
    tree; `resolve` then gives every string the width Blender would give it (module docstring).
    A method the panels call that is not here fails the test, so the stand-in cannot hide a call."""

    def __init__(self, parent: FakeLayout | None = None, kind: str = "column", factor: float = 0.0,
                 columns: int = 0) -> None:
        self.parent, self.kind, self.factor, self.columns = parent, kind, factor, columns
        self.children: list[FakeLayout | Item] = []
        self.enabled = True
        self.active = True
        self.alignment = "EXPAND"
        self.scale_x = self.scale_y = 1.0
        self.use_property_split = parent.use_property_split if parent else False
        self.use_property_decorate = parent.use_property_decorate if parent else True
        self.row_major = False

    def _child(self, kind: str, **options) -> FakeLayout:
        child = FakeLayout(self, kind, **options)
        self.children.append(child)
        return child

    def row(self, align: bool = False, heading: str = "", **_) -> FakeLayout:
        assert not heading, "headings are not modelled"
        return self._child("row")

    def column(self, align: bool = False, heading: str = "", **_) -> FakeLayout:
        assert not heading, "headings are not modelled"
        return self._child("column")

    def box(self) -> FakeLayout:
        return self._child("box")

    def split(self, factor: float = 0.0, align: bool = False) -> FakeLayout:
        return self._child("split", factor=factor)

    def grid_flow(self, row_major: bool = False, columns: int = 0, even_columns: bool = False,
                  even_rows: bool = False, align: bool = False) -> FakeLayout:
        assert columns > 0, "a grid must say its columns to be measured"
        grid = self._child("grid", columns=columns)
        grid.row_major = row_major
        return grid

    def separator(self, factor: float = 1.0, **_) -> None:
        pass

    def label(self, text: str = "", icon: str = "NONE", **_) -> None:
        self.children.append(Item("label", self, text=text, icon=icon))

    def prop(self, data, property: str, text: str | None = None, icon: str = "NONE", expand: bool = False,
             icon_only: bool = False, toggle: int = -1, **_) -> None:
        self.children.append(Item("prop", self, data=data, property=property, text=text, icon=icon,
                                  expand=expand, icon_only=icon_only))

    def operator(self, operator: str, text: str | None = None, icon: str = "NONE", depress: bool = False,
                 **_) -> OperatorProperties:
        self.children.append(Item("operator", self, operator=operator, text=text, icon=icon, depress=depress))
        return OperatorProperties()

    def progress(self, factor: float = 0.0, type: str = "BAR", text: str = "") -> None:
        self.children.append(Item("progress", self, text=text))

    # ------------------------------------------------------------ resolving widths

    def effective_enabled(self) -> bool:
        return self.enabled and (self.parent is None or self.parent.effective_enabled())

    def resolve(self, width: float) -> None:
        """Give each child its width (module docstring), down to every string's slot."""
        inner = width - BOX_PADDING_PX if self.kind == "box" else width
        children = self.children
        if self.kind in ("column", "box") or not children:
            widths = [inner] * len(children)
        elif self.kind == "split":
            first = inner * self.factor if self.factor > 0 else inner / len(children)
            rest = (inner - first) / max(len(children) - 1, 1)
            widths = [first] + [rest] * (len(children) - 1)
        elif self.kind == "grid":
            widths = [inner / self.columns] * len(children)
        else:  # a row: icon-only buttons take one widget unit and padding, the others share the rest
            narrow = [isinstance(c, Item) and c.kind == "operator" and c.what["text"] == "" for c in children]
            fixed = sum(narrow) * (WIDGET_UNIT_PX + TEXT_PADDING_PX)
            share = (inner - fixed) / max(len(children) - sum(narrow), 1)
            widths = [WIDGET_UNIT_PX + TEXT_PADDING_PX if n else share for n in narrow]
        for child, child_width in zip(children, widths):
            if isinstance(child, FakeLayout):
                child.resolve(child_width)
            else:
                _slots(child, child_width)

    def items(self):
        for child in self.children:
            if isinstance(child, FakeLayout):
                yield from child.items()
            else:
                yield child


def _icon(name: str) -> float:
    return 0.0 if name in ("NONE", "") else WIDGET_UNIT_PX


def _slots(item: Item, width: float) -> None:
    what = item.what
    if item.kind in ("label", "progress"):
        item.slots.append((what["text"], width - _icon(what.get("icon", "NONE")) - TEXT_PADDING_PX))
        return
    if item.kind == "operator":
        text = what["text"] if what["text"] is not None else operator_label(what["operator"])
        if text:
            item.slots.append((text, width - _icon(what["icon"]) - TEXT_PADDING_PX))
        return
    rna = what["data"].bl_rna.properties[what["property"]]
    name = what["text"] if what["text"] is not None else rna.name
    split = item.owner.use_property_split and not (what["expand"] and item.owner.kind == "row")
    label_px, value_px = (SPLIT_FACTOR * width, (1 - SPLIT_FACTOR) * width) if split else (0.0, width)
    if split and name:
        item.slots.append((name, label_px - TEXT_PADDING_PX))
    if rna.type == "ENUM":
        names = [e.name for e in rna.enum_items]
        if what["expand"]:
            for enum_name in names:
                item.slots.append((enum_name, value_px / len(names) - TEXT_PADDING_PX))
        else:
            for enum_name in names:
                item.slots.append((enum_name, value_px - WIDGET_UNIT_PX - TEXT_PADDING_PX))
    elif not split and name and not what["icon_only"]:  # a checkbox or field with its name inside
        item.slots.append((name, value_px - WIDGET_UNIT_PX - TEXT_PADDING_PX))


def operator_label(idname: str) -> str:
    module, name = idname.split(".")
    return getattr(getattr(bpy.ops, module), name).get_rna_type().name


def draw(extension, panel_id: str) -> FakeLayout:
    """Draw one of the extension's panels into a fresh recording layout at the sidebar's width
    (nothing drawn if its poll says no)."""
    panel_class = getattr(extension.ui.panel, panel_id)
    layout = FakeLayout()
    if hasattr(panel_class, "poll") and not panel_class.poll(bpy.context):
        return layout
    panel_class.draw(type("Panel", (), {"layout": layout, "settings": getattr(panel_class, "settings", ())})(), bpy.context)
    layout.resolve(CONTENT_PX)
    return layout


def draw_all(extension) -> dict[str, FakeLayout]:
    return {panel_id: draw(extension, panel_id) for panel_id in PANEL_IDS}


def visible_strings(layouts: dict[str, FakeLayout]) -> list[tuple[str, str, float]]:
    """(panel, string, text width available) of every string the panels show."""
    return [(panel_id, text, px) for panel_id, layout in layouts.items() for item in layout.items()
            for text, px in item.slots if text]


def pairs(layout: FakeLayout) -> list[tuple[str, str]]:
    """The (label, value) of every split row whose two sides are labels."""
    found = []

    def walk(node: FakeLayout) -> None:
        for child in node.children:
            if isinstance(child, FakeLayout):
                if child.kind == "split":
                    texts = [item.what["text"] for item in child.items() if item.kind == "label"]
                    if len(texts) == 2:
                        found.append((texts[0], texts[1]))
                walk(child)

    walk(layout)
    return found


def assert_fits(layouts: dict[str, FakeLayout]) -> None:
    average = char_px()
    too_long = [(panel_id, text, len(text), math.floor(px / average), text_px(text), px)
                for panel_id, text, px in visible_strings(layouts)
                if len(text) > math.floor(px / average) or text_px(text) > px]
    assert not too_long, "\n".join(f"{p}: {t!r}: {n} characters (limit {limit}), {w:.0f} px of {px:.0f}"
                                   for p, t, n, limit, w, px in too_long)


# ---------------------------------------------------------------- scenes


def demo_with_notes() -> None:
    """The demo box, plus what makes the report's long lines: a linked duplicate, a mesh without
    material (lighting only, listed as not baked) and a material whose colour comes from a node
    graph (a note)."""
    build_demo_scene()
    bare = bpy.data.objects.new("Bare Box Without Any Material", bpy.data.objects["Tall Block"].data.copy())
    bare.data.materials.clear()
    bare.location = (6.0, 0.0, 0.5)
    bpy.context.scene.collection.objects.link(bare)
    tall = bpy.data.objects["Tall Block"]
    twin = tall.copy()  # shares the mesh
    twin.name = "Tall Block Linked Duplicate"
    twin.location.x += 5.0
    bpy.context.scene.collection.objects.link(twin)
    noisy = principled_material("Painted Plaster With Noise", (0.5, 0.5, 0.5))
    noise = noisy.node_tree.nodes.new("ShaderNodeTexNoise")
    bsdf = next(n for n in noisy.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    noisy.node_tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    bpy.data.objects["Short Block"].data.materials[0] = noisy
    bpy.context.view_layer.update()


def quick_bake(spacing: float = 0.2) -> set[str]:
    props = bpy.context.scene.radiosity
    props.quality = "CUSTOM"
    props.spacing = spacing
    if props.spacing > 0:
        props.resolution = 1 / props.spacing  # one lightmap texel per point
    props.threshold = 0.01
    return bpy.ops.radiosity.bake()


# ---------------------------------------------------------------- tests


def test_the_width_model_matches_the_real_sidebar():
    """The one truncation seen in a real sidebar at its default width (module docstring)."""
    shown, whole = "Use Material Preview or Rendered s", "Use Material Preview or Rendered shading"
    area = CONTENT_PX - WIDGET_UNIT_PX - TEXT_PADDING_PX
    assert text_px(shown) <= area < text_px(whole)
    assert len(shown) <= math.floor(area / char_px()) < len(whole)
    assert 5.0 < char_px() < 6.5  # about half the 11 px em, as for any sans-serif UI font


def test_every_string_fits_before_during_and_after_a_bake(extension):
    demo_with_notes()
    props = bpy.context.scene.radiosity
    for quality in ("DRAFT", "MEDIUM", "HIGH", "REFERENCE", "CUSTOM"):
        props.quality = quality
        assert_fits(draw_all(extension))

    bakes = extension.operators.bake.bakes
    progress = extension.radiosity_addon.progress.Progress("Writing textures", 1.0, 3599.0, 0.001, "textures")
    bakes.running, props.is_baking = running_job(extension, progress), True  # what a running modal bake shows
    try:
        baking = draw_all(extension)
    finally:
        bakes.running, props.is_baking = None, False
    assert_fits(baking)
    assert any(item.kind == "operator" and item.what["operator"] == "radiosity.cancel"
               for item in baking["RADIOSITY_PT_bake"].items())

    assert quick_bake() == {"FINISHED"}
    assert "no material" in props.last_not_baked and "node graph" in props.last_skipped  # the long lines
    after = draw_all(extension)
    assert_fits(after)
    assert len(list(after["RADIOSITY_PT_report_details"].items())) > 2 * len(extension.operators.bake.last_report(
        bpy.context.scene)["effects"])  # a state, a value and its reason per effect

    # wrapped free text keeps every word of the line it wraps, in order: what was left out in Last Bake,
    # the notes (how materials were read, the technical account) in its Details only
    report = extension.operators.bake.last_report(bpy.context.scene)
    assert report["notes"]
    left_out = [line for line in props.last_skipped.splitlines() if line in report["skipped"]]  # beside Not Baked's
    for panel, lines, absent in (("RADIOSITY_PT_report", left_out, report["notes"]),
                                 ("RADIOSITY_PT_report_details", report["notes"], [])):
        shown = " ".join(item.what["text"] for item in after[panel].items()
                         if item.kind == "label" and item.what["icon"] in ("INFO", "BLANK1"))
        for line in lines:
            assert " ".join(extension.ui.panel._artist_words(line).split()) in shown, (panel, line)
        for line in absent:
            assert " ".join(extension.ui.panel._artist_words(line).split()) not in shown, (panel, line)
    listed = " ".join(item.what["text"] for item in after["RADIOSITY_PT_report"].items() if item.kind == "label")
    for line in props.last_not_baked.splitlines():
        assert " ".join(line.split()) in listed, line

    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert_fits(draw_all(extension))


def running_job(extension, progress):
    """A modal bake's job as the panel sees it: its latest progress, 12 minutes in."""
    job = extension.operators.bake.BakeJob.__new__(extension.operators.bake.BakeJob)
    job.latest, job.started = progress, time.monotonic() - 754.0
    return job


def test_the_progress_line_fits(extension):
    """Every phase, share done and time left the bar and its row can show, at the longest."""
    build_demo_scene()
    bake_module = extension.operators.bake
    Progress = extension.radiosity_addon.progress.Progress
    props = bpy.context.scene.radiosity
    shown = []
    try:
        for phase in extension.radiosity_addon.progress.PHASES:
            for fraction in (0.0, 0.5, 1.0):
                for left in (None, 0.4, 59.4, 3599.0, 10 * 3600.0):
                    job = running_job(extension, Progress(phase, fraction, left, 1.0, "form factors 40%"))
                    bake_module.bakes.running, props.is_baking = job, True
                    layout = draw(extension, "RADIOSITY_PT_bake")
                    assert_fits({"RADIOSITY_PT_bake": layout})
                    bar = next(item for item in layout.items() if item.kind == "progress").what["text"]
                    assert bar == f"{phase} {100 * fraction:.0f}%"
                    words = job.words()
                    assert ("Time Left", words[1]) in pairs(layout)
                    # the status bar says the same
                    left = "estimating the time left" if left is None else f"{words[1]} left"
                    assert f"{bar}, {left} (" in job.status()
                    shown.append(words[1])
    finally:
        bake_module.bakes.running, props.is_baking = None, False
    assert {"estimating", "about 1 s", "about 59 s", "about 60 min", "about 10.0 h"} <= set(shown)


def test_labels_use_the_artists_words_and_tooltips_the_terms(extension):
    demo_with_notes()
    props = bpy.context.scene.radiosity
    shown = []
    for quality in ("MEDIUM", "CUSTOM"):
        props.quality = quality
        shown += visible_strings(draw_all(extension))
    assert quick_bake() == {"FINISHED"}
    shown += visible_strings(draw_all(extension))
    jargon = [(panel_id, text) for panel_id, text, _ in shown if any(term.lower() in text.lower() for term in JARGON)]
    assert not jargon, jargon

    # every property and operator the panels show explains itself in its tooltip ...
    drawn = [item for layout in draw_all(extension).values() for item in layout.items()]
    props.quality = "CUSTOM"
    drawn += [item for item in draw(extension, "RADIOSITY_PT_bake").items()]
    for item in drawn:
        if item.kind == "prop":
            rna = item.what["data"].bl_rna.properties[item.what["property"]]
            assert rna.description, rna.identifier
            if rna.type == "ENUM":
                assert all(e.description for e in rna.enum_items), rna.identifier
        elif item.kind == "operator":
            module, name = item.what["operator"].split(".")
            assert getattr(getattr(bpy.ops, module), name).get_rna_type().description, item.what["operator"]
    # ... and the term of art is there, not on the panel
    rna = props.bl_rna.properties
    terms = {"spacing": "VPL", "threshold": "residual", "error_bound": "residual", "visibility": "occlusion", "interreflection": "interreflection",
             "show_points": "VPL"}
    for identifier, term in terms.items():
        assert term in rna[identifier].description, identifier
    assert "VPL" in bpy.ops.radiosity.toggle_points.get_rna_type().description
    details = extension.ui.panel.RADIOSITY_PT_report_details.bl_description
    assert "GMRES" in details and "factor matrix" in details and "hierarchy links" in details


def test_last_bake_keeps_each_label_with_its_value(extension):
    build_demo_scene()
    assert quick_bake() == {"FINISHED"}
    props = bpy.context.scene.radiosity
    found = pairs(draw(extension, "RADIOSITY_PT_report"))
    assert found[:5] == [
        ("Texels", f"{props.last_texels:,}"),
        ("Points", f"{props.last_elements:,}"),
        ("Time", f"{props.last_seconds:.1f} s"),
        ("Error Bound", f"{100 * props.last_residual:.2g}%"),
        ("Stopped", "converged"),
    ], found
    report = extension.operators.bake.last_report(bpy.context.scene)
    details = pairs(draw(extension, "RADIOSITY_PT_report_details"))
    assert details[:2] == [("Solver", "full matrix"), ("Passes", f"{report['gathers']:,}")], details
    labels = extension.ui.panel.EFFECT_LABELS
    expected = [(labels[e["name"]], ("on" if e["enabled"] else "off") + (" (forced)" if e["forced"] else " (auto)"))
                for e in report["effects"]]
    assert details[2:] == expected


def _view_items(extension) -> list[Item]:
    return list(draw(extension, "RADIOSITY_PT_view").items())


def _switches(material_name: str) -> tuple[float, float]:
    """(show the bake, show the flat colour) of the bake's shader group in the material."""
    group = our_nodes(bpy.data.materials[material_name])[0].node_tree.nodes
    return group["Show Bake"].outputs[0].default_value, group["Show Diffuse"].outputs[0].default_value


def test_view_buttons_wait_for_a_bake_and_a_new_bake_shows_baked(extension):
    build_demo_scene()
    props = bpy.context.scene.radiosity
    items = _view_items(extension)
    assert items and not any(item.owner.effective_enabled() for item in items if item.kind in ("prop", "operator"))
    assert not bpy.ops.radiosity.set_view.poll()

    assert quick_bake() == {"FINISHED"}
    assert all(item.owner.effective_enabled() for item in _view_items(extension) if item.kind in ("prop", "operator"))
    assert bpy.ops.radiosity.set_view.poll()
    bpy.ops.radiosity.set_view(mode="DIFFUSE")
    assert _switches("White") == (1.0, 1.0)

    assert quick_bake(spacing=0.25) == {"FINISHED"}  # a bake over a bake
    assert props.view == "BAKED" and _switches("White") == (1.0, 0.0)

    props.view = "ORIGINAL"
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert props.view == "BAKED"
    assert not any(item.owner.effective_enabled() for item in _view_items(extension) if item.kind in ("prop", "operator"))
    assert quick_bake() == {"FINISHED"}  # a bake after Clear
    assert props.view == "BAKED" and _switches("White") == (1.0, 0.0)


# The 3D viewport's default background (theme: gradient from 0x303030 to 0x393939): a point darker
# than its top, 0x39 / 255 = 0.224 in display values, does not stand out against it.
BACKGROUND_DISPLAY = 0x39 / 255


def test_points_are_exposed_for_the_walls(extension):
    """On the demo box the points of every reflecting surface are brighter than the viewport's
    background for at least 90% of them, each wall's median point too; the light's points are white."""
    build_demo_scene()
    assert quick_bake(spacing=0.1) == {"FINISHED"}
    views = extension.operators.views
    assert views.has_points(bpy.context.scene)
    _, colours = views._points[bpy.context.scene.name]
    job = extension.operators.bake.bakes.last
    names = np.array([job.read.scene.surfaces[k].name for k in job.result.element_surface])
    display = colours[:, :3].max(axis=1)
    light = names == "Light"
    assert light.any() and np.all(display[light] > 0.999)
    reflecting = display[~light]
    assert np.mean(reflecting > BACKGROUND_DISPLAY) >= 0.9, np.percentile(reflecting, [10, 50, 90])
    for wall in ("Left Wall", "Right Wall", "Back Wall", "Floor", "Ceiling"):
        assert np.median(display[names == wall]) > BACKGROUND_DISPLAY, wall
    # the colours keep the points' order of brightness (below white)
    brightness = job.result.element_radiosity.max(axis=1)
    order = np.argsort(brightness[~light])
    below = reflecting[order] < 0.999
    assert np.all(np.diff(reflecting[order][below]) >= -1e-6)


def test_point_colours_are_finite_and_emitters_do_not_set_the_exposure(extension):
    point_colours = extension.operators.views.point_colours
    radiosity = np.array([[100.0, 100.0, 100.0], [1.0, 0.5, 0.25], [np.nan, 1.0, np.inf], [0.0, 0.0, 0.0]])
    reflecting = np.array([False, True, True, True])
    colours = point_colours(radiosity, reflecting)
    assert colours.dtype == np.float32 and np.isfinite(colours).all()
    assert colours[0, :3].tolist() == [1.0, 1.0, 1.0] and colours[3, :3].tolist() == [0.0, 0.0, 0.0]
    assert colours[1, 0] > 0.9  # the brightest reflector is near white, not a hundredth of the emitter
    assert np.all(colours[:, 3] == 1.0)
    assert np.isfinite(point_colours(np.zeros((3, 3)), np.ones(3, bool))).all()
