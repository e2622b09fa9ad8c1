"""Cycles as reference and as competitor: bake an engine Scene's diffuse light into the engine's own
lightmap UVs with the bpy module.

One Blender object per engine Surface: vertices = positions, faces = patch corners, a UV layer
`Lightmap` holding the engine's Lightmap.uv per patch corner, and one material per (object,
reflectance, emission): Diffuse BSDF (Lambert, roughness 0) of colour = reflectance, plus on emitters
an Emission of colour x strength = exitance / pi (radiance), multiplied by (1 - Backfacing) so the
emitter is one-sided like the engine's. The scene's lamps become Blender lights and its sky the world's
uniform Background (black when the scene has none); a surface's shading normals (corner_normals) become
custom split normals. Each material's active Image Texture node
is a float image of the lightmap size, so `bpy.ops.object.bake(type='DIFFUSE',
pass_filter={'DIRECT', 'INDIRECT', 'COLOR'})` writes reflectance x irradiance / pi: outgoing diffuse
radiance, the unit of the engine's lightmap (radiosity / pi) minus emission, which the caller adds.

Cycles is set to converge to the same physics: 1024 diffuse and total bounces (Russian roulette
still ends paths, unbiased), no direct or indirect clamp, no glossy/transmission, no denoising,
margin 0, and images pre-filled with -1 so uncovered texels stay recognisable.
"""
from __future__ import annotations

import time

import numpy as np

SENTINEL = -1.0
MAX_MATERIALS = 64  # distinct (reflectance, emission) pairs an object gets one material each for
ALBEDO, RADIANCE = "bake_albedo", "bake_radiance"  # face-corner colour attributes beyond that


def _new_material(bpy, name: str, reflectance, emission_radiance, image):
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5.0
        material.use_nodes = True
    tree = material.node_tree
    for node in list(tree.nodes):
        tree.nodes.remove(node)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Roughness"].default_value = 0.0
    if reflectance is None:  # per face-corner attributes (reflectance and, where emission_radiance > 0, radiance)
        albedo = tree.nodes.new("ShaderNodeAttribute")
        albedo.attribute_name = ALBEDO
        tree.links.new(albedo.outputs["Color"], diffuse.inputs["Color"])
    else:
        diffuse.inputs["Color"].default_value = (*[float(c) for c in reflectance], 1.0)
    shader = diffuse.outputs["BSDF"]
    peak = float(np.max(emission_radiance))
    if peak > 0:
        emit = tree.nodes.new("ShaderNodeEmission")
        if reflectance is None:
            radiance = tree.nodes.new("ShaderNodeAttribute")
            radiance.attribute_name = RADIANCE
            tree.links.new(radiance.outputs["Color"], emit.inputs["Color"])
            peak = 1.0
        else:
            emit.inputs["Color"].default_value = (*[float(c) / peak for c in emission_radiance], 1.0)
        geometry = tree.nodes.new("ShaderNodeNewGeometry")
        front = tree.nodes.new("ShaderNodeMath")
        front.operation = "MULTIPLY_ADD"  # backfacing * (-peak) + peak
        front.inputs[1].default_value = -peak
        front.inputs[2].default_value = peak
        tree.links.new(geometry.outputs["Backfacing"], front.inputs[0])
        tree.links.new(front.outputs["Value"], emit.inputs["Strength"])
        add = tree.nodes.new("ShaderNodeAddShader")
        tree.links.new(shader, add.inputs[0])
        tree.links.new(emit.outputs["Emission"], add.inputs[1])
        shader = add.outputs["Shader"]
        try:
            material.cycles.emission_sampling = "FRONT"
        except (AttributeError, TypeError):
            pass
    tree.links.new(shader, out.inputs["Surface"])
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    tree.nodes.active = texture
    texture.select = True
    return material


class CyclesBaker:
    """Holds a bpy scene built from an engine Scene and its lightmaps; bakes it at any sample count."""

    def __init__(self, scene, lightmaps) -> None:
        import bpy

        self.bpy = bpy
        bpy.ops.wm.read_homefile(use_empty=True)
        self.context_scene = bpy.context.scene
        self._setup_render()
        self.objects = []
        self.images = []
        self.sizes = []
        for index, (surface, lightmap) in enumerate(zip(scene.surfaces, lightmaps)):
            self._add_surface(index, surface, lightmap)
        for lamp in getattr(scene, "lamps", []):
            self._add_lamp(lamp)
        sky = np.asarray(getattr(scene, "sky", np.zeros(3)), dtype=np.float64)
        if sky.max() > 0:
            background = self.context_scene.world.node_tree.nodes["Background"]
            background.inputs["Color"].default_value = (*[float(c) for c in sky], 1.0)
            background.inputs["Strength"].default_value = 1.0

    def _add_lamp(self, lamp) -> None:
        """A Blender light with the engine Lamp's physical meaning (the inverse of operators/scene_io's
        lamp_from_light: energy is watts, or W/m^2 for a sun; lights point along their local -Z)."""
        from mathutils import Matrix, Vector

        bpy = self.bpy
        light = bpy.data.lights.new(lamp.name, lamp.kind.upper())
        light.energy = float(lamp.power)
        light.color = tuple(float(c) for c in lamp.colour)
        if lamp.kind in ("point", "spot"):
            light.shadow_soft_size = float(lamp.radius)
            if hasattr(light, "use_soft_falloff"):
                light.use_soft_falloff = bool(lamp.soft_falloff)
            if lamp.kind == "spot":
                light.spot_size = float(lamp.spot_size)
                light.spot_blend = float(lamp.spot_blend)
        elif lamp.kind == "sun":
            light.angle = 2.0 * float(lamp.radius)
        else:
            light.shape = lamp.shape.upper()
            light.size = float(lamp.size[0])
            if lamp.shape in ("rectangle", "ellipse"):
                light.size_y = float(lamp.size[1])
        obj = bpy.data.objects.new(lamp.name, light)
        z = -np.asarray(lamp.direction, dtype=np.float64)
        x = np.asarray(lamp.axis_u, dtype=np.float64)
        if abs(x @ z) > 0.99 or np.linalg.norm(x) < 0.5:
            x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
        x = x - (x @ z) * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        basis = Matrix([[x[k], y[k], z[k]] for k in range(3)]).to_4x4()
        obj.matrix_world = Matrix.Translation(Vector([float(c) for c in lamp.position])) @ basis
        self.context_scene.collection.objects.link(obj)

    def _setup_render(self) -> None:
        bpy = self.bpy
        sc = self.context_scene
        sc.render.engine = "CYCLES"
        cy = sc.cycles
        cy.device = "CPU"
        cy.use_denoising = False
        for name, value in (
            ("max_bounces", 1024), ("diffuse_bounces", 1024), ("glossy_bounces", 0),
            ("transmission_bounces", 0), ("volume_bounces", 0), ("transparent_max_bounces", 0),
            ("sample_clamp_direct", 0.0), ("sample_clamp_indirect", 0.0), ("caustics_reflective", False),
            ("caustics_refractive", False), ("use_adaptive_sampling", False), ("blur_glossy", 0.0),
        ):
            if hasattr(cy, name):
                setattr(cy, name, value)
        world = bpy.data.worlds.new("black")
        if world.node_tree is None:
            world.use_nodes = True
        background = world.node_tree.nodes.get("Background")
        if background is not None:
            background.inputs["Color"].default_value = (0, 0, 0, 1)
            background.inputs["Strength"].default_value = 0.0
        sc.world = world
        bake = sc.render.bake
        bake.margin = 0
        bake.use_clear = False
        bake.target = "IMAGE_TEXTURES"

    def _add_surface(self, index: int, surface, lightmap) -> None:
        bpy = self.bpy
        name = f"surface{index}"
        corners = surface.patch_corners
        faces = [tuple(int(v) for v in c if v >= 0) for c in corners]
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata([tuple(map(float, p)) for p in surface.positions], [], faces)
        mesh.update()
        assert len(mesh.polygons) == len(faces), "Blender dropped or merged faces"
        if getattr(surface, "corner_normals", None) is not None:
            loop_normals = np.concatenate([surface.corner_normals[p, : len(f)] for p, f in enumerate(faces)])
            mesh.polygons.foreach_set("use_smooth", np.ones(len(faces), dtype=bool))
            mesh.normals_split_custom_set([tuple(map(float, n)) for n in loop_normals])
        loop_uv = np.concatenate([lightmap.uv[p, : len(f)] for p, f in enumerate(faces)])
        # The same layout and its point mirror (u, v) -> (1 - u, 1 - v), which maps texel (x, y) onto
        # texel (w - 1 - x, h - 1 - y) exactly. Cycles bakes a texel only if its centre is inside a
        # UV triangle by its rasteriser's edge rule, so texels centred on chart borders (xatlas puts
        # borders on texel centres) are baked on some sides only; the mirror bakes the other sides.
        for layer_name, uv in (("Lightmap", loop_uv), ("LightmapMirror", 1.0 - loop_uv)):
            layer = mesh.uv_layers.new(name=layer_name)
            layer.data.foreach_set("uv", uv.astype(np.float32).ravel())
        image = bpy.data.images.new(f"{name}_bake", lightmap.width, lightmap.height, float_buffer=True, alpha=True)
        # One material per distinct (reflectance, emission) on this object; past MAX_MATERIALS (a
        # texture flattened per face) one material reading both from face-corner colour attributes.
        keys = np.concatenate([surface.reflectance, surface.emission], axis=1)
        unique, inverse = np.unique(keys, axis=0, return_inverse=True)
        if len(unique) > MAX_MATERIALS:
            sizes = np.array([len(f) for f in faces])
            for attribute, values in ((ALBEDO, surface.reflectance), (RADIANCE, surface.emission / np.pi)):
                layer = mesh.color_attributes.new(attribute, "FLOAT_COLOR", "CORNER")
                rgba = np.concatenate([np.repeat(values, sizes, axis=0), np.ones((int(sizes.sum()), 1))], axis=1)
                layer.data.foreach_set("color", rgba.astype(np.float32).ravel())
            mesh.materials.append(_new_material(bpy, f"{name}_attributes", None, surface.emission.max(axis=0) / np.pi, image))
            inverse = np.zeros(len(faces), dtype=np.int64)
        else:
            for k, key in enumerate(unique):
                mesh.materials.append(_new_material(bpy, f"{name}_m{k}", key[:3], key[3:] / np.pi, image))
        mesh.polygons.foreach_set("material_index", inverse.astype(np.int32).ravel())
        mesh.update()
        obj = bpy.data.objects.new(name, mesh)
        self.context_scene.collection.objects.link(obj)
        bake_margin_type = getattr(self.context_scene.render.bake, "margin_type", None)
        if bake_margin_type is not None:
            self.context_scene.render.bake.margin_type = "EXTEND"
        self.objects.append(obj)
        self.images.append(image)
        self.sizes.append((lightmap.width, lightmap.height))

    def bake(self, samples: int, seed: int = 0, mirror: bool = False, margin: int = 0,
             passes: tuple[str, ...] = ("DIRECT", "INDIRECT"), margin_type: str | None = None) -> tuple[list[np.ndarray], float]:
        """Returns one (h, w, 3) float64 radiance image per surface in the engine's texel layout
        (SENTINEL where Cycles baked nothing) and the wall seconds of the bake call.
        mirror: bake through the mirrored UV layer (then flipped back). margin: Cycles' own
        fill of texels next to charts, as a user would bake (0 for the reference); margin_type:
        how it fills them ("EXTEND", or Blender's default "ADJACENT_FACES"; None keeps "EXTEND").
        passes: the light baked, ("DIRECT",) for direct light only (always times the colour)."""
        bpy = self.bpy
        bake_settings = self.context_scene.render.bake
        if hasattr(bake_settings, "margin_type"):
            bake_settings.margin_type = margin_type or "EXTEND"
        cy = self.context_scene.cycles
        cy.samples = int(samples)
        cy.seed = int(seed)
        layer_name = "LightmapMirror" if mirror else "Lightmap"
        for obj in self.objects:
            layer = obj.data.uv_layers[layer_name]
            obj.data.uv_layers.active = layer
            layer.active_render = True
        for image, (w, h) in zip(self.images, self.sizes):
            image.pixels.foreach_set(np.full(w * h * 4, SENTINEL, dtype=np.float32))
        bpy.ops.object.select_all(action="DESELECT")
        for obj in self.objects:
            obj.select_set(True)
        bpy.context.view_layer.objects.active = self.objects[0]
        start = time.perf_counter()
        bpy.ops.object.bake(type="DIFFUSE", pass_filter={*passes, "COLOR"}, margin=margin, use_clear=False)
        seconds = time.perf_counter() - start
        out = []
        for image, (w, h) in zip(self.images, self.sizes):
            buf = np.empty(w * h * 4, dtype=np.float32)
            image.pixels.foreach_get(buf)
            pixels = buf.reshape(h, w, 4)[..., :3].astype(np.float64)
            out.append(pixels[::-1, ::-1].copy() if mirror else pixels)
        return out, seconds
