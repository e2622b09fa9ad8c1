"""The real-assets bench's assets and scenes, shared by its engine side (bench/real_assets.py) and
its Blender side (bench/real_assets_blender.py): how each asset is set up, and an engine Scene as
plain data between their processes."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
BOUNCE_ONLY = 0.01  # a texel whose direct light is under this share of its light is bounce-only

# Per asset (matched on the file name): how it is lit, the camera (location, target, lens in mm),
# the exposure of both pictures, and which presets get a Cycles comparison in a full run (Cycles'
# cost follows the texel count; Sponza's is about 20 spp-seconds per thousand texels here).
SETUPS = {
    "sponza": dict(sun=(3.0, (0.35, -0.25, -0.90), 1.0), sky=(0.30, 0.38, 0.50), camera=((-10, -2, 1), (10, 1, 3), 18),
                   exposure=1.5, compare=("DRAFT", "REFERENCE")),
    "helmet": dict(sun=(3.0, (-0.4, 0.6, -0.7), 1.0), sky=(0.30, 0.38, 0.50), camera=((1.6, -3.4, 0.9), (0, 0, 0.1), 50),
                   exposure=0.0, compare=("DRAFT", "MEDIUM")),
    "lantern": dict(sun=(3.0, (-0.5, 0.5, -0.7), 1.0), sky=(0.30, 0.38, 0.50), camera=((12, -32, 17), (4, 0, 14), 40),
                    exposure=0.0, compare=("DRAFT", "MEDIUM")),
    "room": dict(sun=(4.0, (-0.35, -0.75, -0.55), 0.5), sky=(0.25, 0.32, 0.45), camera=((2.7, -2.2, 1.7), (-1.0, 1.0, 0.6), 20),
                 exposure=1.0, compare=("DRAFT", "MEDIUM")),
}


def asset_key(path: str) -> str:
    stem = Path(path).stem.lower()
    return next((key for key in SETUPS if key in stem), stem)


# ---------------------------------------------------------------- scenes as plain data between processes


def scene_to_plain(scene) -> dict:
    """An engine Scene (of any module path: the extension's copy inside Blender) as dicts of arrays."""
    return {"surfaces": [{f.name: getattr(s, f.name) for f in fields(s)} for s in scene.surfaces],
            "lamps": [{f.name: getattr(lamp, f.name) for f in fields(lamp)} for lamp in scene.lamps],
            "sky": np.asarray(scene.sky)}


def scene_from_plain(plain: dict):
    from radiosity_addon.scene import Lamp, Scene, Surface

    return Scene([Surface(**s) for s in plain["surfaces"]], [Lamp(**lamp) for lamp in plain["lamps"]], plain["sky"])


def flattened(scene):
    """The scene with every texture replaced by its value at each face's centroid (the albedos and
    emission both bakes of the Cycles comparison use)."""
    from dataclasses import replace

    from radiosity_addon.preparation.materials import element_colours

    surfaces = []
    for s in scene.surfaces:
        if (s.reflectance_texture < 0).all() and (s.emission_texture < 0).all():
            surfaces.append(s)
            continue
        corners = s.patch_corners
        count = np.where(corners[:, 3] >= 0, 4, 3)
        xyz = s.positions[np.where(corners < 0, corners[:, :1], corners)]
        centroid = np.where((count == 4)[:, None], xyz.mean(axis=1), xyz[:, :3].mean(axis=1))
        reflectance, emission = element_colours(s, np.arange(s.patch_count), centroid)
        surfaces.append(replace(s, reflectance=np.clip(reflectance, 0, 1), emission=emission, textures=[], material_uv=None,
                                reflectance_texture=None, emission_texture=None))
    return type(scene)(surfaces, scene.lamps, scene.sky)
