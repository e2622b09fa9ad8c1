"""Reading a bake back as the renderer sees it, for the tests: the atlas, each rendered copy's
lightmap coordinates (the writer's corner attribute plus its instancer's offset, as the shader
computes them), and Cycles' Diffuse bake of the same scene through those coordinates.

The Cycles reference: every rendered surface copy is realized as a plain mesh object in a scene of
its own (its evaluated mesh, `bpy.data.meshes.new_from_object`, at its instance's world matrix, with
its materials, the lamps linked in, the same world), with a real UV layer holding its atlas
coordinates, and Cycles bakes DIFFUSE (direct, indirect, colour) into one atlas-sized image with
bounce and clamp limits lifted, margin 0 and the image prefilled with alpha 0, so alpha tells which
texels Cycles baked itself.
"""
from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

SENTINEL = -1.0


def tagged(collection, role: str) -> list:
    return [item for item in collection if item.get("radiosity_baker") == role]


def atlas() -> bpy.types.Image:
    found = tagged(bpy.data.images, "atlas")
    assert len(found) == 1, [i.name for i in bpy.data.images]
    return found[0]


def pixels(image: bpy.types.Image) -> np.ndarray:
    width, height = image.size
    values = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(values)
    return values.reshape(height, width, 4).astype(np.float64)


def attribute_name() -> str:
    found = tagged(bpy.data.node_groups, "writer")
    assert len(found) == 1
    return found[0]["attribute"]


def our_modifiers(obj: bpy.types.Object) -> list:
    return [m for m in obj.modifiers if m.type == "NODES" and m.node_group is not None
            and m.node_group.get("radiosity_baker") == "writer"]


def our_nodes(material: bpy.types.Material) -> list:
    return [n for n in material.node_tree.nodes if n.type == "GROUP" and n.node_tree is not None
            and n.node_tree.get("radiosity_baker") == "shader"]


def shown_coordinates(attribute: np.ndarray | None, loops: int, obj: bpy.types.Object,
                      instancer: bpy.types.Object | None):
    """(L, 2) atlas coordinates and (L,) whether the material shows the bake there, for one rendered
    copy (the shader group's arithmetic: attribute (u, v, id) + the instancer's COPY offset, shown
    when id is the object's own and COPY's code lets it)."""
    values = np.zeros((loops, 3)) if attribute is None else attribute.astype(np.float64)
    holder = instancer if instancer is not None and "radiosity_baker_copy" in instancer else obj
    copy = np.array(holder.get("radiosity_baker_copy", (0.0, 0.0, 0.0)), dtype=np.float64)
    own = float(obj.get("radiosity_baker_id", 0.0))
    shown = (values[:, 2] > 0.5) & (np.abs(values[:, 2] - own) < 0.25) & \
        ((abs(copy[2] - own) < 0.25) | (abs(copy[2] + 1.0) < 0.25))
    return values[:, :2] + copy[:2], shown


def _arrays(mesh: bpy.types.Mesh) -> dict:
    """What rebuilds a mesh as rendered: corners, faces, materials, shading normals and our attribute."""
    def get(collection, name, count, dtype, width=1):
        values = np.empty(count * width, dtype=dtype)
        collection.foreach_get(name, values)
        return values.reshape(-1, width) if width > 1 else values

    loops = len(mesh.loops)
    data = dict(co=get(mesh.vertices, "co", len(mesh.vertices), np.float32, 3),
                loop_total=get(mesh.polygons, "loop_total", len(mesh.polygons), np.int32),
                loop_vertex=get(mesh.loops, "vertex_index", loops, np.int32),
                material_index=get(mesh.polygons, "material_index", len(mesh.polygons), np.int32),
                normals=get(mesh.corner_normals, "vector", loops, np.float32, 3))
    attribute = mesh.attributes.get(attribute_name())
    data["attribute"] = get(attribute.data, "vector", loops, np.float32, 3) if attribute is not None else None
    return data


def _mesh(name: str, data: dict) -> bpy.types.Mesh:
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(data["co"]))
    mesh.vertices.foreach_set("co", data["co"].ravel())
    mesh.loops.add(len(data["loop_vertex"]))
    mesh.loops.foreach_set("vertex_index", data["loop_vertex"])
    mesh.polygons.add(len(data["loop_total"]))
    starts = np.concatenate([[0], np.cumsum(data["loop_total"])[:-1]]).astype(np.int32)
    mesh.polygons.foreach_set("loop_start", starts)
    mesh.polygons.foreach_set("loop_total", data["loop_total"])
    mesh.polygons.foreach_set("material_index", data["material_index"])
    mesh.update()
    mesh.validate()
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), dtype=bool))
    mesh.normals_split_custom_set([tuple(n) for n in data["normals"]])
    return mesh


def rendered_copies() -> list[dict]:
    """Every rendered mesh copy of the view layer: name, original object, instancer, matrix, a
    plain mesh datablock rebuilt from its evaluated mesh (corners, faces, material slots and shading
    normals as rendered), its materials, atlas coordinates and shown flags."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    found = []
    for instance in depsgraph.object_instances:  # read only while iterating: instances are temporary
        evaluated = instance.object
        if evaluated.type != "MESH" or evaluated.original.hide_render or not len(evaluated.data.polygons):
            continue
        obj = evaluated.original
        parent = instance.parent.original if instance.parent is not None else None
        instancer = parent if instance.is_instance and parent is not None and parent != obj else None
        found.append(dict(object=obj, instancer=instancer, matrix=np.array(instance.matrix_world),
                          data=_arrays(evaluated.data),
                          materials=[s.material.original if s.material else None for s in evaluated.material_slots]))
    out = []
    counts: dict = {}
    for item in found:
        obj, instancer = item["object"], item["instancer"]
        key = (instancer.name if instancer else None, obj.name)
        counts[key] = counts.get(key, 0) + 1
        mesh = _mesh("copy " + obj.name, item["data"])
        uv, shown = shown_coordinates(item["data"]["attribute"], len(item["data"]["loop_vertex"]), obj, instancer)
        out.append(dict(name=obj.name if instancer is None else f"{instancer.name} / {obj.name}",
                        number=counts[key], object=obj, instancer=instancer, matrix=item["matrix"], mesh=mesh,
                        uv=uv, shown=shown, materials=item["materials"]))
    return out


ON_EDGE = 0.01  # texels: float32 UVs of a few hundred texels agree to ~1e-4 texel, and a tie moves a centre ~1e-3


def _edge(o: np.ndarray, d: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Twice the signed area of (o, d, p) for each point p: which side of the line o -> d it lies."""
    return (d[0] - o[0]) * (p[..., 1] - o[1]) - (d[1] - o[1]) * (p[..., 0] - o[0])


def texel_mask(uv: np.ndarray, triangles: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(h, w) texels whose centre lies strictly inside one of the (T, 3) corner triangles in atlas
    space, more than ON_EDGE texels from its edges. A centre on an edge is left out: on a chart's
    border (where the layout puts them) or on the crease between two faces of a thin strip, which
    face it belongs to is a rasteriser's tie-break on float32 UVs, and either face's light is a
    correct value for it."""
    width, height = size
    mask = np.zeros((height, width), dtype=bool)
    for a, b, c in (uv[triangles] * [width, height]):
        low = np.floor(np.minimum(np.minimum(a, b), c)).astype(int)
        high = np.ceil(np.maximum(np.maximum(a, b), c)).astype(int)
        xs, ys = np.meshgrid(np.arange(max(low[0], 0), min(high[0], width)) + 0.5,
                             np.arange(max(low[1], 0), min(high[1], height)) + 0.5)
        if xs.size == 0:
            continue
        p = np.stack([xs, ys], -1)
        # signed distances in texels from the three edges' lines
        e0, e1, e2 = (_edge(o, d, p) / max(float(np.hypot(*(d - o))), 1e-12) for o, d in ((a, b), (b, c), (c, a)))
        inside = ((e0 > ON_EDGE) & (e1 > ON_EDGE) & (e2 > ON_EDGE)) | ((e0 < -ON_EDGE) & (e1 < -ON_EDGE) & (e2 < -ON_EDGE))
        mask[ys[inside].astype(int), xs[inside].astype(int)] = True
    return mask


def cycles_diffuse(copies: list[dict], samples: int, seed: int) -> np.ndarray:
    """(h, w, 4) Cycles' Diffuse bake (direct + indirect, colour) of the realized copies into the
    atlas layout; alpha 1 where Cycles baked the texel, 0 elsewhere."""
    source = bpy.context.scene
    width, height = atlas().size
    scene = bpy.data.scenes.get("Cycles Reference")
    if scene is None:
        scene = bpy.data.scenes.new("Cycles Reference")
        scene.world = source.world
        for obj in source.objects:
            if obj.type == "LIGHT" and not obj.hide_render and obj.visible_get():
                scene.collection.objects.link(obj)
        for copy in copies:
            mesh = copy["mesh"]
            layer = mesh.uv_layers.new(name="Reference Lightmap")
            layer.data.foreach_set("uv", copy["uv"].astype(np.float32).ravel())
            mesh.uv_layers.active = layer
            layer.active_render = True
            faces = np.empty(len(mesh.polygons), dtype=np.int32)
            mesh.polygons.foreach_get("material_index", faces)
            mesh.materials.clear()  # which zeroes every face's material index
            for material in copy["materials"]:
                mesh.materials.append(material)
            mesh.polygons.foreach_set("material_index", faces)
            realized = bpy.data.objects.new("ref " + copy["name"], mesh)
            realized.matrix_world = Matrix(copy["matrix"].tolist())
            scene.collection.objects.link(realized)
            copy["realized"] = realized
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device, cy.samples, cy.seed = "CPU", samples, seed
    cy.use_denoising = False
    cy.use_adaptive_sampling = False
    cy.sample_clamp_direct = cy.sample_clamp_indirect = 0.0
    cy.max_bounces = cy.diffuse_bounces = 1024
    cy.glossy_bounces = cy.transmission_bounces = cy.volume_bounces = 0
    cy.caustics_reflective = cy.caustics_refractive = False
    scene.render.bake.margin = 0
    target = bpy.data.images.get("Cycles Reference") or bpy.data.images.new(
        "Cycles Reference", width, height, float_buffer=True, alpha=True)
    target.pixels.foreach_set(np.zeros(width * height * 4, dtype=np.float32))
    materials = {m for c in copies for m in c["materials"] if m is not None}
    for material in materials:
        tree = material.node_tree
        node = tree.nodes.get("Cycles Target") or tree.nodes.new("ShaderNodeTexImage")
        node.name = "Cycles Target"
        node.image = target
        tree.nodes.active = node
    view_layer = scene.view_layers[0]
    baked = [scene.objects[c["realized"].name] for c in copies if c["shown"].any()]
    for obj in scene.objects:
        obj.select_set(obj in baked, view_layer=view_layer)
    view_layer.objects.active = baked[0]
    with bpy.context.temp_override(scene=scene, view_layer=view_layer, active_object=baked[0], object=baked[0],
                                   selected_objects=baked, selected_editable_objects=baked):
        result = bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT", "COLOR"}, margin=0,
                                     use_clear=False)
    assert result == {"FINISHED"}, result
    return pixels(target)


def object_texels(obj: bpy.types.Object) -> np.ndarray:
    """(N, 4) the covered texels of the object's own lightmap rectangle (the bounding box of the
    coordinates its rendered mesh reads; chart corners sit on texel centres, so the box is exact)."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    data = _arrays(evaluated.data)
    uv, shown = shown_coordinates(data["attribute"], len(data["loop_vertex"]), obj, None)
    assert shown.all(), f"'{obj.name}' does not show its bake"
    image = pixels(atlas())
    height, width = image.shape[:2]
    x0, y0 = np.floor(uv.min(axis=0) * [width, height]).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0) * [width, height]).astype(int)
    block = image[y0:y1, x0:x1].reshape(-1, 4)
    return block[block[:, 3] > 0]


def surface_mean(obj: bpy.types.Object) -> np.ndarray:
    """(3,) the object's shown lightmap averaged over its surface: each render triangle's area times
    the atlas read (nearest texel) at its three points (2/3, 1/6, 1/6) — the mean light over the
    object, whatever how its charts happen to be cut into texels."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.data
    data = _arrays(mesh)
    uv, shown = shown_coordinates(data["attribute"], len(data["loop_vertex"]), obj, None)
    assert shown.all(), f"'{obj.name}' does not show its bake"
    mesh.calc_loop_triangles()
    loops = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("loops", loops)
    loops = loops.reshape(-1, 3)
    world = np.array(obj.matrix_world)
    xyz = data["co"][data["loop_vertex"][loops]].astype(np.float64) @ world[:3, :3].T
    area = 0.5 * np.linalg.norm(np.cross(xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0]), axis=1)
    image = pixels(atlas())
    height, width = image.shape[:2]
    rule = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
    points = np.einsum("qk,tkd->tqd", rule, uv[loops])  # (T, 3, 2)
    x = np.clip((points[..., 0] * width).astype(int), 0, width - 1)
    y = np.clip((points[..., 1] * height).astype(int), 0, height - 1)
    values = image[y, x, :3].mean(axis=1)  # (T, 3)
    return (area[:, None] * values).sum(axis=0) / area.sum()
