"""Blender light units against physical ones, measured with Cycles. One command:

    .venv/bin/python -m bench.lamp_calibration [--samples 256] [--size 64] [--json bench/results/lamp_calibration.json]

A white Diffuse BSDF plane (reflectance 1, 6 m x 6 m, z = 0) under one Blender light at a time, black
world, is baked by Cycles (`bpy.ops.object.bake(type='DIFFUSE', pass_filter={'DIRECT', 'COLOR'})`)
into a float image through a 0..1 UV layout. That bake is outgoing radiance rho E / pi, so pi x texel
is Cycles' irradiance E. Each texel's E is divided by the irradiance the *physical* model of
radiosity_addon.scene.Lamp predicts for the same Blender numbers taken literally (energy as watts,
or as W/m^2 for the sun):

    point, spot  E = (P / 4 pi) cos(theta) / d^2 (spot: times Blender's smoothstep cone mask)
    sun          E = S cos(theta)
    area         E = L x (Lambert form factor to the lamp's shape), L = P / (pi A)

The mean of that ratio over the lit texels is the conversion factor scene_io applies
(Blender energy x factor = physical power). Its spread over the texels shows whether the model's
shape (falloff, cosine, cone, form factor) matches Cycles, not only its scale.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from bench import results
from bench.truth import lambert_polygon

HALF = 3.0  # plane half-width (m)
HEIGHT = 2.0  # lamp height (m)
SUPER = 4  # the expectation is averaged over SUPER x SUPER points per texel (Cycles filters over the texel)


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def spot_mask(cos_angle: np.ndarray, spot_size: float, blend: float) -> np.ndarray:
    """Cycles' spot_light_attenuation (kernel/light/spot.h): smoothstep((cos - cos_half) * spot_smooth),
    spot_smooth = 1 / ((1 - cos_half) * blend) (a hard edge for blend 0)."""
    cos_half = math.cos(spot_size / 2)
    if blend <= 0:
        return (cos_angle > cos_half).astype(np.float64)
    return smoothstep((cos_angle - cos_half) / ((1.0 - cos_half) * blend))


def shape_polygon(shape: str, size_x: float, size_y: float, k: int = 256) -> np.ndarray:
    """(K, 2) lamp-local outline; disks and ellipses as a 256-gon (area error 1e-4)."""
    if shape in ("SQUARE", "RECTANGLE"):
        hx, hy = size_x / 2, size_y / 2
        return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    angles = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return np.stack([size_x / 2 * np.cos(angles), size_y / 2 * np.sin(angles)], axis=1)


def polygon_area(outline: np.ndarray) -> float:
    x, y = outline[:, 0], outline[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


class Bench:
    def __init__(self, size: int, samples: int) -> None:
        import bpy

        self.bpy = bpy
        self.size = size
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        self.scene = scene
        scene.render.engine = "CYCLES"
        cy = scene.cycles
        cy.device = "CPU"
        cy.samples = samples
        cy.use_denoising = False
        cy.use_adaptive_sampling = False
        cy.sample_clamp_direct = 0.0
        cy.sample_clamp_indirect = 0.0
        world = bpy.data.worlds.new("black")
        if world.node_tree is None:
            world.use_nodes = True
        background = world.node_tree.nodes["Background"]
        background.inputs["Color"].default_value = (0, 0, 0, 1)
        background.inputs["Strength"].default_value = 0.0
        scene.world = world
        scene.render.bake.margin = 0

        mesh = bpy.data.meshes.new("plane")
        mesh.from_pydata([(-HALF, -HALF, 0), (HALF, -HALF, 0), (HALF, HALF, 0), (-HALF, HALF, 0)], [], [(0, 1, 2, 3)])
        uv = mesh.uv_layers.new(name="UV")
        uv.data.foreach_set("uv", np.array([0, 0, 1, 0, 1, 1, 0, 1], dtype=np.float32))
        material = bpy.data.materials.new("white")
        if material.node_tree is None:
            material.use_nodes = True
        tree = material.node_tree
        for node in list(tree.nodes):
            tree.nodes.remove(node)
        out = tree.nodes.new("ShaderNodeOutputMaterial")
        diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
        diffuse.inputs["Color"].default_value = (1, 1, 1, 1)
        diffuse.inputs["Roughness"].default_value = 0.0
        tree.links.new(diffuse.outputs["BSDF"], out.inputs["Surface"])
        self.image = bpy.data.images.new("bake", size, size, float_buffer=True)
        texture = tree.nodes.new("ShaderNodeTexImage")
        texture.image = self.image
        tree.nodes.active = texture
        mesh.materials.append(material)
        self.plane = bpy.data.objects.new("plane", mesh)
        scene.collection.objects.link(self.plane)
        centres = (np.arange(size) + 0.5) / size * 2 * HALF - HALF
        x, y = np.meshgrid(centres, centres)  # row = v (y), column = u (x)
        self.centres = np.stack([x, y, np.zeros_like(x)], axis=-1).reshape(-1, 3)
        self.points = self.centres
        texel = 2 * HALF / size
        sub = (np.arange(SUPER) + 0.5) / SUPER - 0.5
        sx, sy = np.meshgrid(sub * texel, sub * texel)
        self.sub_offsets = np.stack([sx.ravel(), sy.ravel(), np.zeros(SUPER * SUPER)], axis=1)
        self.lamp_object = None

    def set_lamp(self, kind: str, location=(0.0, 0.0, HEIGHT), rotation=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0),
                 **settings):
        bpy = self.bpy
        if self.lamp_object is not None:
            bpy.data.objects.remove(self.lamp_object, do_unlink=True)
        light = bpy.data.lights.new(kind.lower(), kind)
        for name, value in settings.items():
            setattr(light, name, value)
        obj = bpy.data.objects.new(kind.lower(), light)
        obj.location = location
        obj.rotation_euler = rotation
        obj.scale = scale
        self.scene.collection.objects.link(obj)
        self.lamp_object = obj
        bpy.context.view_layer.update()
        return obj

    def irradiance(self) -> np.ndarray:
        """(size*size,) Cycles irradiance pi x baked radiance (green channel; the lamps are white)."""
        bpy = self.bpy
        bpy.ops.object.select_all(action="DESELECT")
        self.plane.select_set(True)
        bpy.context.view_layer.objects.active = self.plane
        bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "COLOR"}, margin=0, use_clear=True)
        pixels = np.empty(self.size * self.size * 4, dtype=np.float32)
        self.image.pixels.foreach_get(pixels)
        return math.pi * pixels.reshape(-1, 4)[:, 1].astype(np.float64)

    def texel_average(self, physical) -> np.ndarray:
        total = np.zeros(len(self.centres))
        for offset in self.sub_offsets:
            self.points = self.centres + offset
            total += physical(self)
        self.points = self.centres
        return total / len(self.sub_offsets)

    def frame(self):
        m = np.array(self.lamp_object.matrix_world, dtype=np.float64)
        position = m[:3, 3]
        axes = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
        return position, -axes[:, 2], axes[:, 0], axes[:, 1]  # position, direction (-Z), local X, local Y


def physical_point(bench: Bench, power: float) -> np.ndarray:
    position, _, _, _ = bench.frame()
    offset = position[None, :] - bench.points
    d2 = np.einsum("ij,ij->i", offset, offset)
    cos = offset[:, 2] / np.sqrt(d2)
    return power / (4 * np.pi) * np.maximum(cos, 0) / d2


def physical_spot(bench: Bench, power: float, spot_size: float, blend: float) -> np.ndarray:
    position, direction, _, _ = bench.frame()
    to_point = bench.points - position[None, :]
    cos_axis = (to_point @ direction) / np.linalg.norm(to_point, axis=1)
    return physical_point(bench, power) * spot_mask(cos_axis, spot_size, blend)


def physical_sun(bench: Bench, strength: float) -> np.ndarray:
    _, direction, _, _ = bench.frame()
    return np.full(len(bench.points), strength * max(0.0, -direction[2]))


def physical_area(bench: Bench, power: float, shape: str, size_x: float, size_y: float) -> np.ndarray:
    position, _, axis_x, axis_y = bench.frame()
    outline = shape_polygon(shape, size_x, size_y)
    area = polygon_area(outline) if shape in ("SQUARE", "RECTANGLE") else math.pi * size_x * size_y / 4
    polygon = position[None, :] + outline[:, :1] * axis_x[None, :] + outline[:, 1:] * axis_y[None, :]
    normals = np.tile([0.0, 0.0, 1.0], (len(bench.points), 1))
    radiance = power / (math.pi * area)
    return radiance * math.pi * lambert_polygon(bench.points, normals, polygon)


def cases():
    """(label, lamp kind, object placement, light settings, physical irradiance fn, mask fn)."""
    tilt = (math.radians(30), 0.0, 0.0)
    turn = (0.0, 0.0, math.radians(30))
    return [
        ("point r=0", "POINT", {}, dict(energy=1000.0, shadow_soft_size=0.0),
         lambda b: physical_point(b, 1000.0)),
        ("point r=0.1", "POINT", {}, dict(energy=1000.0, shadow_soft_size=0.1),
         lambda b: physical_point(b, 1000.0)),
        ("point r=0.1 exposure 1", "POINT", {}, dict(energy=500.0, shadow_soft_size=0.1, exposure=1.0),
         lambda b: physical_point(b, 1000.0)),
        ("spot 90deg blend 0", "SPOT", {}, dict(energy=1000.0, shadow_soft_size=0.0, spot_size=math.radians(90), spot_blend=0.0),
         lambda b: physical_spot(b, 1000.0, math.radians(90), 0.0)),
        ("spot 90deg blend 0.5", "SPOT", {}, dict(energy=1000.0, shadow_soft_size=0.0, spot_size=math.radians(90), spot_blend=0.5),
         lambda b: physical_spot(b, 1000.0, math.radians(90), 0.5)),
        ("spot 60deg blend 0.2 tilted", "SPOT", {"rotation": tilt}, dict(energy=1000.0, shadow_soft_size=0.05, spot_size=math.radians(60), spot_blend=0.2),
         lambda b: physical_spot(b, 1000.0, math.radians(60), 0.2)),
        ("sun tilted 30deg", "SUN", {"rotation": tilt}, dict(energy=3.0, angle=math.radians(0.526)),
         lambda b: physical_sun(b, 3.0)),
        ("area square 1", "AREA", {}, dict(energy=1000.0, shape="SQUARE", size=1.0),
         lambda b: physical_area(b, 1000.0, "SQUARE", 1.0, 1.0)),
        ("area rectangle 2x0.5 turned", "AREA", {"rotation": turn}, dict(energy=1000.0, shape="RECTANGLE", size=2.0, size_y=0.5),
         lambda b: physical_area(b, 1000.0, "RECTANGLE", 2.0, 0.5)),
        ("area disk 1", "AREA", {}, dict(energy=1000.0, shape="DISK", size=1.0),
         lambda b: physical_area(b, 1000.0, "DISK", 1.0, 1.0)),
        ("area ellipse 2x0.5", "AREA", {}, dict(energy=1000.0, shape="ELLIPSE", size=2.0, size_y=0.5),
         lambda b: physical_area(b, 1000.0, "ELLIPSE", 2.0, 0.5)),
        ("area square 1 object scale 2", "AREA", {"scale": (2.0, 2.0, 2.0)}, dict(energy=1000.0, shape="SQUARE", size=1.0),
         lambda b: physical_area(b, 1000.0, "SQUARE", 2.0, 2.0)),  # object scale multiplies the size
        # EEVEE-only: Cycles ignores the light's Diffuse factor (measured factor 2: the full 2000 W)
        ("point diffuse_factor 0.5", "POINT", {}, dict(energy=2000.0, shadow_soft_size=0.0, diffuse_factor=0.5),
         lambda b: physical_point(b, 1000.0)),
        ("point colour (1,0.5,0.25), green", "POINT", {}, dict(energy=2000.0, shadow_soft_size=0.0, color=(1.0, 0.5, 0.25)),
         lambda b: physical_point(b, 1000.0)),
        ("area square 2 normalize off", "AREA", {}, dict(energy=250.0, shape="SQUARE", size=2.0, normalize=False),
         lambda b: physical_area(b, 1000.0, "SQUARE", 2.0, 2.0)),  # expected: energy x area if not normalised
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=256)
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--only", default="", help="run the cases whose label contains this")
    args = parser.parse_args()
    bench = Bench(args.size, args.samples)
    rows = []
    print(f"{'case':32s} {'factor':>9s} {'core':>9s} {'spread':>8s} {'p05':>8s} {'p95':>8s} {'texels':>6s} {'s':>5s}")
    for label, kind, placement, settings, physical in cases():
        if args.only and args.only not in label:
            continue
        bench.set_lamp(kind, **placement, **settings)
        start = time.perf_counter()
        measured = bench.irradiance()
        seconds = time.perf_counter() - start
        expected = bench.texel_average(physical)
        lit = expected > 0.05 * expected.max()
        ratio = measured[lit] / expected[lit]
        factor = float(measured[lit].sum() / expected[lit].sum())
        # texels wholly inside the lit region (a spot's cone edge is filtered differently by Cycles'
        # bake than by our box average, which only shows within a texel of the edge)
        core = lit.copy()
        if kind == "SPOT":
            power = settings["energy"] * 2 ** settings.get("exposure", 0.0)
            core &= expected >= 0.999 * bench.texel_average(partial(physical_point, power=power))
        core_factor = float(measured[core].sum() / expected[core].sum())
        dark = ~lit & (expected == 0)
        row = dict(case=label, kind=kind, settings=settings, factor=factor, core_factor=core_factor,
                   ratio_std=float(ratio.std()), ratio_p05=float(np.percentile(ratio, 5)),
                   ratio_p95=float(np.percentile(ratio, 95)), texels=int(lit.sum()),
                   dark_max=float(measured[dark].max()) if dark.any() else 0.0, seconds=seconds,
                   samples=args.samples)
        rows.append(row)
        print(f"{label:32s} {factor:9.5f} {core_factor:9.5f} {row['ratio_std']:8.4f} {row['ratio_p05']:8.4f} {row['ratio_p95']:8.4f} "
              f"{row['texels']:6d} {seconds:5.1f}" + (f"  dark max {row['dark_max']:.3g}" if dark.any() else ""),
              flush=True)
    if args.json is not None:
        results.write(args.json, {"cases": rows}, results.command_line(__spec__.name), default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
