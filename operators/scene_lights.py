"""Blender lights and world -> engine Lamps and a uniform sky, in physical units.

Everything here only reads.
"""
from __future__ import annotations

import math

import bpy
import numpy as np

from ..radiosity_addon.scene import Lamp
from .scene_materials import image_linear_rgb, resolve

# --- lamps and world --------------------------------------------------------------------------
#
# Blender's light units, measured against the physical model of radiosity_addon.scene.Lamp with Cycles
# bakes of a white plane (bench/lamp_calibration.py, 256 samples, 64 x 64 texels; the ratio is Cycles'
# irradiance over the model's for the Blender numbers taken literally, mean over the lit texels):
#   point  energy P watts -> intensity P / (4 pi) W/sr:   ratio 1.0000 (radius 0), 0.9986 (radius 0.1 m at 2 m)
#          radius r: Soft Falloff off is a sphere (exactly the point's irradiance above the horizon),
#          on (the default) a disc facing the receiver, I cos / (d^2 + r^2): Cycles' point.h; measured
#          on a floor 1 m below a 0.3 m lamp, ours / Cycles per brightness octile 0.9998-1.0021 for
#          the sphere (tests/blender/test_lamps_textures_world.py checks both)
#   spot   the same intensity inside the cone:            ratio 1.0001 (blend 0, inside), 1.0002 (blend 0.5);
#          Cycles' mask is smoothstep((cos - cos(size/2)) / ((1 - cos(size/2)) blend)), the engine's
#   sun    strength S -> irradiance S W/m^2 facing it:    ratio 1.0000
#   area   energy P watts over the shape, one-sided:      ratio 1.0000 (square, rectangle), 1.0001 (disk, ellipse)
#          "Normalize" off: energy is per m^2 (ratio 1.0000 with power = energy x area); object scale
#          multiplies the size (ratio 1.0000)
#   every lamp: exposure multiplies by 2^exposure (ratio 0.9986 = the radius case), colour per channel;
#   the light's Diffuse factor is EEVEE-only: Cycles ignores it (measured ratio 2.000 for factor 0.5).
# So no conversion factor is needed in Blender 5.0: Blender's lamp units are the physical ones.


def lamp_from_light(obj: bpy.types.Object, name: str, notes: list[str], matrix: np.ndarray | None = None) -> Lamp | None:
    """The engine Lamp of an evaluated Blender light object, in physical units (see above); `matrix`
    is its world transform (an instance's), the object's own by default."""
    light = obj.data
    matrix = np.array(obj.matrix_world if matrix is None else matrix, dtype=np.float64)
    position = matrix[:3, 3]
    scale = np.linalg.norm(matrix[:3, :3], axis=0)
    direction = -matrix[:3, 2]  # lights point along their local -Z
    axis_u = matrix[:3, 0]
    power = float(light.energy) * 2.0 ** float(getattr(light, "exposure", 0.0))  # 4.2 has no exposure
    colour = np.array(light.color[:3], dtype=np.float64)
    _note_settings_ignored(obj, name, notes)
    kind = light.type
    if kind in ("POINT", "SPOT"):
        lamp = Lamp(name=name, kind=kind.lower(), colour=colour, power=power, position=position,
                    direction=direction, radius=float(light.shadow_soft_size), axis_u=axis_u,
                    soft_falloff=bool(getattr(light, "use_soft_falloff", False)))
        if kind == "SPOT":
            lamp.spot_size = float(light.spot_size)
            lamp.spot_blend = float(light.spot_blend)
            if getattr(light, "use_square", False):
                notes.append(f"lamp '{name}': square spot baked as a round cone")
            if np.ptp(scale) > 1e-6 * scale.max():
                notes.append(f"lamp '{name}': non-uniform object scale (an elliptic cone in Cycles) ignored")
        return lamp
    if kind == "SUN":
        return Lamp(name=name, kind="sun", colour=colour, power=power, position=position,
                    direction=direction, radius=0.5 * float(light.angle), axis_u=axis_u)
    if kind == "AREA":
        return _area_lamp(light, name, notes, scale,
                          dict(colour=colour, power=power, position=position, direction=direction, axis_u=axis_u))
    notes.append(f"lamp '{name}': light type {kind} not supported")
    return None


def _note_settings_ignored(obj: bpy.types.Object, name: str, notes: list[str]) -> None:
    """Note the light's settings that the bake does not follow."""
    light = obj.data
    if getattr(light, "use_temperature", False):
        notes.append(f"lamp '{name}': colour temperature not read; used its Color only")
    if getattr(light, "use_nodes", False):
        notes.append(f"lamp '{name}': light node tree ignored; used its Color and Power")
    if abs(float(getattr(light, "diffuse_factor", 1.0)) - 1.0) > 1e-6:
        notes.append(f"lamp '{name}': Diffuse factor ignored (EEVEE only; Cycles ignores it too)")
    if not light.use_shadow or not obj.visible_shadow:
        notes.append(f"lamp '{name}': casts no shadow in Blender; baked with shadows")


def _area_lamp(light: bpy.types.AreaLight, name: str, notes: list[str], scale: np.ndarray, common: dict) -> Lamp | None:
    """The engine Lamp of an area light whose object is scaled by `scale` along its axes; `common`
    holds the fields every kind of lamp has (colour, power, position, direction, axis_u). None
    (noted) for a light of zero size."""
    shape = light.shape
    size_x = float(light.size) * scale[0]
    size_y = float(light.size_y if shape in ("RECTANGLE", "ELLIPSE") else light.size) * scale[1]
    if shape == "SQUARE" and not math.isclose(size_x, size_y):
        shape = "RECTANGLE"
    if shape == "DISK" and not math.isclose(size_x, size_y):
        shape = "ELLIPSE"
    if size_x <= 0 or size_y <= 0:
        notes.append(f"lamp '{name}': zero size, not baked")
        return None
    area = size_x * size_y * (math.pi / 4 if shape in ("DISK", "ELLIPSE") else 1.0)
    if not getattr(light, "normalize", True):
        common["power"] *= area  # measured: with Normalize off the energy is per square metre
    if float(getattr(light, "spread", math.pi)) < math.pi - 1e-6:
        notes.append(f"lamp '{name}': Spread {math.degrees(light.spread):.0f} deg baked as 180 deg (Lambertian)")
    return Lamp(name=name, kind="area", shape=shape.lower(), size=(size_x, size_y), **common)


def lamp_skip_reason(obj: bpy.types.Object) -> str | None:
    """Why a light in the render takes no part in the bake (None: it shoots)."""
    if not obj.visible_diffuse:
        return "its Ray Visibility excludes Diffuse"
    light = obj.data
    if light.type == "AREA" and getattr(light.cycles, "is_portal", False):
        return "a light portal (emits nothing)"
    if light.energy <= 0 or max(light.color) <= 0:
        return "zero power"
    return None


def _environment_mean(node: bpy.types.Node, notes: list[str]) -> np.ndarray | None:
    """Solid-angle mean colour of an equirectangular Environment Texture's image."""
    if node.image is None or node.projection != "EQUIRECTANGULAR":
        return None
    rgb = image_linear_rgb(node.image, notes)
    if rgb is None:
        return None
    rows = rgb.shape[0]
    latitude = (np.arange(rows) + 0.5) / rows * math.pi - math.pi / 2  # row 0 at the bottom
    weight = np.cos(latitude)
    return (rgb.mean(axis=1) * weight[:, None]).sum(axis=0) / weight.sum()


def read_world(scene: bpy.types.Scene, notes: list[str]) -> np.ndarray:
    """Sky radiance (3,) of the scene's world: Background Color x Strength (Blender's radiance units,
    the same as an Emission shader's), or a fallback with a note for worlds that are not uniform."""
    world = scene.world
    if world is None:
        return np.zeros(3)
    visibility = getattr(world, "cycles_visibility", None)
    if visibility is not None and not visibility.diffuse:
        notes.append(f"world '{world.name}': its Ray Visibility excludes Diffuse; no sky light")
        return np.zeros(3)
    fallback = np.array(world.color[:3], dtype=np.float64)
    tree = world.node_tree
    if tree is None:
        return np.clip(fallback, 0, None)
    out = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    if out is None:
        out = next((n for n in tree.nodes if n.type == "OUTPUT_WORLD"), None)
    found = resolve(out.inputs["Surface"])[0] if out is not None else None
    if found is None or not found.is_output:
        return np.zeros(3)
    node = found.node
    if node.type != "BACKGROUND":
        notes.append(f"world '{world.name}': shader {node.type} not understood; used its Viewport Display colour")
        return np.clip(fallback, 0, None)
    strength_socket = node.inputs["Strength"]
    if strength_socket.is_linked:
        notes.append(f"world '{world.name}': Background Strength is linked; used its value {strength_socket.default_value:.3g}")
    strength = float(strength_socket.default_value)
    colour_socket = node.inputs["Color"]
    colour = np.array(colour_socket.default_value[:3], dtype=np.float64)
    if colour_socket.is_linked:
        source = resolve(colour_socket)[0]
        node = source.node if source.is_output else None
        mean = _environment_mean(node, notes) if node is not None and node.type == "TEX_ENVIRONMENT" else None
        if mean is not None:
            colour = mean
            notes.append(f"world '{world.name}': environment image '{node.image.name}' baked as a uniform sky "
                         f"of its mean colour {tuple(round(float(c), 4) for c in colour)}")
        else:
            colour = fallback
            notes.append(f"world '{world.name}': Background Color is a node graph (not uniform); "
                         f"baked as a uniform sky of its Viewport Display colour")
    return np.clip(np.nan_to_num(colour * strength), 0, None)
