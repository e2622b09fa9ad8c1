"""The sidebar's settings are checked as stored before a bake: the fields' limits bind only the
sidebar, and a script or an ID property can hold any number (Blender would clamp or read it as 0)."""
from __future__ import annotations

import math

import bpy
import pytest

from scripts.demo_scene import build_demo_scene

IMAGE = "Radiosity Lightmap"

BAD = [("spacing", -1.0), ("spacing", math.nan), ("spacing", math.inf),
       ("threshold", 2.0), ("threshold", 1.0), ("threshold", -1.0), ("threshold", math.nan),
       ("time_limit", -5.0), ("time_limit", math.nan), ("time_limit", math.inf)]


@pytest.mark.parametrize("name, value", BAD, ids=[f"{n}={v}" for n, v in BAD])
def test_bad_stored_setting_is_refused_naming_it(name, value):
    build_demo_scene()
    props = bpy.context.scene.radiosity
    props.quality = "CUSTOM"
    props.spacing = 0.25
    if props.spacing > 0:
        props.resolution = 1 / props.spacing  # one lightmap texel per point
    props[name] = value  # as a script or an old file could store it, past the field's limits
    with pytest.raises(RuntimeError) as raised:
        bpy.ops.radiosity.bake()
    message = str(raised.value).strip()
    assert len(message.splitlines()) == 1, message
    label = props.bl_rna.properties[name].name  # as the sidebar shows it
    assert f"'{label}'" in message and f"{value:g}" in message, message
    assert IMAGE not in bpy.data.images  # nothing was baked


def test_zero_threshold_and_time_limit_mean_automatic_and_no_limit():
    build_demo_scene()
    props = bpy.context.scene.radiosity
    props.quality = "CUSTOM"
    props.spacing = 0.25
    if props.spacing > 0:
        props.resolution = 1 / props.spacing  # one lightmap texel per point
    props.threshold = 0.0
    props.time_limit = 0.0
    settings = props.to_settings(bpy.context.view_layer)
    assert settings.threshold is None and settings.time_limit is None
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert "8-bit" in props.last_stop_reason


def test_a_bad_cluster_address_is_refused_naming_the_setting():
    build_demo_scene()
    props = bpy.context.scene.radiosity
    props.quality = "CUSTOM"
    props.spacing = 0.25
    if props.spacing > 0:
        props.resolution = 1 / props.spacing  # one lightmap texel per point
    props.cluster = "foo"
    with pytest.raises(RuntimeError) as raised:
        bpy.ops.radiosity.bake()
    message = str(raised.value).strip()
    assert len(message.splitlines()) == 1 and "'Cluster'" in message and "'foo'" in message, message
    assert IMAGE not in bpy.data.images


def test_the_cluster_setting_is_in_a_closed_advanced_panel(extension):
    panel = bpy.types.RADIOSITY_PT_advanced
    assert panel.bl_label == "Advanced" and panel.bl_parent_id == "RADIOSITY_PT_bake"
    assert "DEFAULT_CLOSED" in panel.bl_options
    setting = bpy.context.scene.radiosity.bl_rna.properties["cluster"]
    assert setting.default == "" and "Dask scheduler address" in setting.description
    assert "empty = this computer" in setting.description
