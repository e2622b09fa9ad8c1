"""The built-in demo scene (a Cornell-like box with two blocks), the furniture blockout (a table and
a chair under a low sun), and small scene-building helpers.

The demo is what scripts/bake.py bakes when no .blend is given; both serve the Blender tests and the
benchmarks.
"""
from __future__ import annotations

import math

import bpy
import bmesh
from mathutils import Euler, Vector


def principled_material(name: str, colour: tuple[float, float, float]) -> bpy.types.Material:
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5.0
        material.use_nodes = True
    bsdf = material.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    material.diffuse_color = (*colour, 1.0)
    return material


def emission_material(name: str, colour: tuple[float, float, float], strength: float) -> bpy.types.Material:
    """A material whose surface is an Emission shader (Blender strength = radiance)."""
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5.0
        material.use_nodes = True
    tree = material.node_tree
    for node in list(tree.nodes):
        if node.type != "OUTPUT_MATERIAL":
            tree.nodes.remove(node)
    output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    emit = tree.nodes.new("ShaderNodeEmission")
    emit.inputs["Color"].default_value = (*colour, 1.0)
    emit.inputs["Strength"].default_value = strength
    tree.links.new(emit.outputs["Emission"], output.inputs["Surface"])
    return material


def mesh_object(name: str, vertices, faces, material: bpy.types.Material | None,
                collection: bpy.types.Collection | None = None) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in vertices], [], [tuple(f) for f in faces])
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    if material is not None:
        mesh.materials.append(material)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def quad_object(name: str, corners, material, collection=None) -> bpy.types.Object:
    """One quad face; corners counter-clockwise seen from the side it faces."""
    return mesh_object(name, corners, [(0, 1, 2, 3)], material, collection)


def box_object(name: str, size: tuple[float, float, float], location, rotation_z_degrees: float,
               material, collection=None) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new(name, mesh)
    obj.scale = size
    obj.location = location
    obj.rotation_euler = Euler((0.0, 0.0, math.radians(rotation_z_degrees)))
    mesh.materials.append(material)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def engine_scene_objects(scene, collection: bpy.types.Collection | None = None) -> list[bpy.types.Object]:
    """An engine Scene (radiosity_addon.scene: surfaces of polygon patches) as Blender meshes, one
    object per surface: a Principled material per distinct reflectance, an Emission material (its
    strength the radiance, exitance / pi) per distinct emission; lamps and sky are not made."""
    materials = {}
    objects = []
    for surface in scene.surfaces:
        mesh = bpy.data.meshes.new(surface.name)
        faces = [tuple(int(v) for v in corners if v >= 0) for corners in surface.patch_corners]
        mesh.from_pydata([tuple(map(float, p)) for p in surface.positions], [], faces)
        indices = []
        for patch in range(surface.patch_count):
            key = tuple(map(float, surface.reflectance[patch])) + tuple(map(float, surface.emission[patch]))
            if key not in materials:
                emission = max(key[3:])
                materials[key] = (emission_material(f"m{len(materials)}", tuple(e / emission for e in key[3:]), emission / math.pi)
                                  if emission > 0 else principled_material(f"m{len(materials)}", key[:3]))
            if materials[key].name not in mesh.materials:
                mesh.materials.append(materials[key])
            indices.append(list(mesh.materials).index(materials[key]))
        mesh.polygons.foreach_set("material_index", indices)
        mesh.update()
        obj = bpy.data.objects.new(surface.name, mesh)
        (collection or bpy.context.scene.collection).objects.link(obj)
        objects.append(obj)
    return objects


def clear_scene(scene: bpy.types.Scene | None = None) -> None:
    scene = scene or bpy.context.scene
    for obj in list(scene.objects):
        bpy.data.objects.remove(obj, do_unlink=True)


def build_demo_scene(light_strength: float = 40.0) -> bpy.types.Scene:
    """Cornell-like box: x, y in [-1, 1], z in [0, 2], open towards -y where the camera stands."""
    scene = bpy.context.scene
    clear_scene(scene)
    white = principled_material("White", (0.73, 0.73, 0.73))
    red = principled_material("Red", (0.63, 0.065, 0.05))
    green = principled_material("Green", (0.14, 0.45, 0.091))
    light = emission_material("Ceiling Light", (1.0, 0.85, 0.65), light_strength)

    quad_object("Floor", [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], white)
    quad_object("Ceiling", [(-1, -1, 2), (-1, 1, 2), (1, 1, 2), (1, -1, 2)], white)
    quad_object("Back Wall", [(-1, 1, 0), (1, 1, 0), (1, 1, 2), (-1, 1, 2)], white)
    quad_object("Left Wall", [(-1, -1, 0), (-1, 1, 0), (-1, 1, 2), (-1, -1, 2)], red)
    quad_object("Right Wall", [(1, 1, 0), (1, -1, 0), (1, -1, 2), (1, 1, 2)], green)
    h = 0.25
    quad_object("Light", [(-h, -h, 1.98), (-h, h, 1.98), (h, h, 1.98), (h, -h, 1.98)], light)
    box_object("Tall Block", (0.55, 0.55, 1.2), (-0.35, 0.3, 0.6), 20.0, white)
    box_object("Short Block", (0.55, 0.55, 0.55), (0.4, -0.3, 0.275), -18.0, white)

    camera_data = bpy.data.cameras.new("Camera")
    camera_data.lens = 38.0
    camera = bpy.data.objects.new("Camera", camera_data)
    camera.location = (0.0, -3.7, 1.0)
    camera.rotation_euler = Euler((math.radians(90.0), 0.0, 0.0))
    scene.collection.objects.link(camera)
    scene.camera = camera

    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    if world.node_tree is None:  # Blender < 5.0
        world.use_nodes = True
    background = world.node_tree.nodes.get("Background")
    if background is not None:
        background.inputs["Strength"].default_value = 0.0
    scene.render.resolution_x = scene.render.resolution_y = 512
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    return scene


FURNITURE_WALL_Y = 3.5  # the wall's plane; the floor spans x in [-5, 5], y in [-3.5, 3.5]


def _light_object(name: str, kind: str, location, direction, **settings) -> bpy.types.Object:
    """A lamp pointing along `direction` (lights shine along their local -Z); `settings` that this
    Blender's lights lack (4.2 has no Normalize) are left out."""
    light = bpy.data.lights.new(name, kind)
    for key, value in settings.items():
        if hasattr(light, key):
            setattr(light, key, value)
    obj = bpy.data.objects.new(name, light)
    obj.location = location
    obj.rotation_euler = (-Vector(direction)).to_track_quat("Z", "Y").to_euler()
    bpy.context.scene.collection.objects.link(obj)
    return obj


def build_furniture_scene() -> bpy.types.Scene:
    """A furniture blockout in metres: a 10 x 7 m floor by a 10 x 3 m wall, a table (1.6 x 0.9 m top
    at 0.77 m on four 6 cm legs) and a chair (four 4 cm legs, a back) on the floor, about 104 m^2 of
    surface. A low sun (20 degrees up, half a degree wide) casts the legs' long, sharp shadows across
    the floor and up the wall; a 1.2 x 0.6 m softbox (an area lamp) hangs 1.2 m over the table; the
    sky is dim. Every material is a Principled BSDF of roughness 1. The camera looks at the table
    from the front, above; the frame holds only floor, wall and furniture."""
    scene = bpy.context.scene
    clear_scene(scene)
    floor = principled_material("Floor", (0.45, 0.36, 0.27))
    wall = principled_material("Wall", (0.75, 0.74, 0.7))
    wood = principled_material("Table Wood", (0.55, 0.38, 0.22))
    paint = principled_material("Chair Paint", (0.25, 0.35, 0.6))
    y = FURNITURE_WALL_Y
    quad_object("Floor", [(-5, -y, 0), (5, -y, 0), (5, y, 0), (-5, y, 0)], floor)
    quad_object("Wall", [(-5, y, 0), (5, y, 0), (5, y, 3), (-5, y, 3)], wall)
    cx, cy = 0.0, 1.0  # the table's centre on the floor
    box_object("Table Top", (1.6, 0.9, 0.05), (cx, cy, 0.745), 0.0, wood)
    for i, (dx, dy) in enumerate(((-0.72, -0.37), (0.72, -0.37), (-0.72, 0.37), (0.72, 0.37))):
        box_object(f"Table Leg {i}", (0.06, 0.06, 0.72), (cx + dx, cy + dy, 0.36), 0.0, wood)
    sx, sy, turn = 1.25, 0.2, -25.0  # the chair, pulled out from the table's right end and turned
    rotation = Euler((0.0, 0.0, math.radians(turn))).to_matrix()
    centre = Vector((sx, sy, 0.0))
    box_object("Chair Seat", (0.42, 0.42, 0.04), centre + Vector((0, 0, 0.45)), turn, paint)
    for i, (dx, dy) in enumerate(((-0.18, -0.18), (0.18, -0.18), (-0.18, 0.18), (0.18, 0.18))):
        box_object(f"Chair Leg {i}", (0.04, 0.04, 0.43), centre + rotation @ Vector((dx, dy, 0.215)), turn, paint)
    box_object("Chair Back", (0.42, 0.04, 0.45), centre + rotation @ Vector((0, 0.19, 0.695)), turn, paint)

    sun_direction = Vector((0.45, 0.75, -math.tan(math.radians(20.0)) * math.hypot(0.45, 0.75)))
    _light_object("Low Sun", "SUN", (0, 0, 5), sun_direction, energy=5.0, angle=math.radians(0.5))
    _light_object("Softbox", "AREA", (cx, cy, 2.0), (0, 0, -1), energy=12.0, shape="RECTANGLE",
                  size=1.2, size_y=0.6)

    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    if world.node_tree is None:  # Blender < 5.0
        world.use_nodes = True
    background = world.node_tree.nodes.get("Background")
    background.inputs["Color"].default_value = (0.05, 0.06, 0.08, 1.0)
    background.inputs["Strength"].default_value = 1.0

    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.lens = 32.0
    camera.location = (0.6, -3.0, 2.1)
    camera.rotation_euler = (Vector((0.2, 1.4, 0.35)) - camera.location).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.resolution_x, scene.render.resolution_y = 480, 300
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    return scene


def default_camera(scene: bpy.types.Scene) -> bpy.types.Object:
    """A temporary camera framing every visible mesh from the front-above (-y, +z) side."""
    points = [obj.matrix_world @ Vector(c) for obj in scene.objects if obj.type == "MESH"
              and obj.visible_get() for c in obj.bound_box]
    if not points:
        points = [Vector((0, 0, 0))]
    low = Vector((min(p.x for p in points), min(p.y for p in points), min(p.z for p in points)))
    high = Vector((max(p.x for p in points), max(p.y for p in points), max(p.z for p in points)))
    centre = (low + high) / 2
    radius = max((high - low).length / 2, 1e-3)
    data = bpy.data.cameras.new("Radiosity Render Camera")
    camera = bpy.data.objects.new("Radiosity Render Camera", data)
    direction = Vector((0.0, -1.0, 0.5)).normalized()
    camera.location = centre + direction * radius * 3.0
    camera.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(camera)
    return camera
