"""The live preview of a running bake: the lightmaps so far, drawn over the viewport's meshes.

Why a draw handler and not an image in the file: the preview must never touch the user's data, so
that Cancel leaves the file exactly as it was and a save or an undo during a bake never holds a
half-made lightmap. A `gpu` draw handler reads nothing of the file and writes nothing into it: it
draws the engine's own copy of the baked surfaces (world-space triangles, read when the bake
started) textured with each preview lightmap, in every shading mode. It is dropped on every exit
(cancelled, failed, file closed, add-on disabled; finished: once the viewport has drawn the baked
materials under it and stopped redrawing, so that EEVEE's grey while it compiles their shaders
never shows, bake.py `_finish_under_preview`).

Frames are made off Blender's main thread (`make_frame`, in the thread that reads the bake's
process): each preview lightmap grown past its charts (so filtering never pulls in black). The main
thread only swaps the frame in; the draw handler uploads it once (`_draw`, only in a window: there
is no GPU in background mode).

What it draws is what the baked material will show: a lightmap that stores the light arriving
(irradiance / pi) is multiplied by each face's diffuse albedo and the face's own emitted radiance is
added, as the baked material does (wiring.py); a texture's albedo is its face's mean colour here.
That radiance goes through the viewport's colour management as the finished bake's does: the
scene's view transform and look in Material Preview, all of the scene's colour settings (exposure,
gamma, curves, white balance too) in Rendered and in Material Preview with the scene's lights or
world, Standard in Solid (view_lut.kind_of, as Blender picks them). The shader looks the radiance up in a table of that colour management (view_lut.py: a 33^3
lattice of scene-linear colours saved with `save_render` once per bake and read back) and writes
display code values. The overlay buffer a POST_VIEW handler draws into is sRGB-encoded (a value of
0.5 shows as 185 of 255 in a Blender 4.3 window), so the shader writes each code value's sRGB
decoding and the display gets the code value. The table reproduces `save_render` within 0.65 of
255 on Standard and on average 0.2 of 255 on AgX (tests/blender/test_view_lut.py bounds it). The
preview leaves out the material's specular, which the baked material keeps. In a Blender 4.3
window (bench/window_preview.py, Material Preview), the finished lightmaps drawn this way differ
from the baked materials by 3.5 (demo) and 6.3 (furnished blockout) of 255 at the median visible
point under AgX, 5.0 and 7.8 under Standard; when the preview wrote scene-linear values clipped
to [0, 1], 6.8 and 24.3 under AgX (blown out), 5.0 and 8.7 under Standard.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import bpy
import numpy as np

from ..radiosity_addon.lightmaps.textures import dilate
from . import view_lut

log = logging.getLogger(__name__)

GROW_TEXELS = 2  # preview texels grown past chart borders
# Drawn this share of the way towards the eye (perspective) or this share of the clip range nearer
# (orthographic), so the preview wins the depth test against the meshes it lies on.
DEPTH_NUDGE = 1e-3


@dataclass
class Surfaces:
    """The baked surfaces as the preview draws them: per engine surface, its triangles' corners in
    world space (3T, 3) float32; what the material makes of a texel at each corner, radiance =
    albedo x texel + emission, both (3T, 3) float32; and, to index the lightmap UVs per triangle
    corner, each triangle's patch and corner slots."""

    corners: list[np.ndarray]
    albedo: list[np.ndarray]
    emission: list[np.ndarray]
    patch_of_tri: list[np.ndarray]
    slots: list[np.ndarray]

    @staticmethod
    def of(scene, store: str = "irradiance") -> Surfaces:
        """`store` as the bake's settings say: "irradiance" (the material multiplies by the albedo and
        adds the emission) or "radiosity" (the texel is the face's radiance already)."""
        corners, albedo, emission, patches, slots = [], [], [], [], []
        for surface in scene.surfaces:
            tris, patch_of_tri = surface.triangles()
            corner_patch = np.repeat(patch_of_tri, 3)
            corners.append(np.ascontiguousarray(surface.positions[tris].reshape(-1, 3), dtype=np.float32))
            if store == "irradiance":
                albedo.append(np.ascontiguousarray(surface.reflectance[corner_patch], dtype=np.float32))
                emission.append(np.ascontiguousarray(surface.emission[corner_patch] / np.pi, dtype=np.float32))
            else:
                albedo.append(np.ones((len(corner_patch), 3), dtype=np.float32))
                emission.append(np.zeros((len(corner_patch), 3), dtype=np.float32))
            patches.append(patch_of_tri)
            slots.append(surface.triangle_corner_slots())
        return Surfaces(corners, albedo, emission, patches, slots)


@dataclass
class Layer:
    """One surface of a frame (`surface`: its index in the engine scene): triangle corners, their
    albedo and emission (Surfaces) and lightmap UVs (3T, 2), and the lightmap as scene-linear RGBA
    (alpha: covered), rows from the bottom, (height * width * 4) float32."""

    surface: int
    corners: np.ndarray
    albedo: np.ndarray
    emission: np.ndarray
    uv: np.ndarray
    pixels: np.ndarray
    width: int
    height: int


@dataclass
class Frame:
    layers: list[Layer]
    phase: str
    number: int


# The largest texel value kept: a half float holds up to 65504; past the colour table's top node
# (view_lut.decode(1), 257) every value shows alike anyway.
TEXEL_MAX = 1e4
# The preview's shader: a texel of light x the corner's albedo + its emission, the radiance the
# baked material shows, through the viewport's colour management (the table of view_lut.py,
# trilinearly, as view_lut.lookup), written as the linear value whose sRGB encoding is that display
# code value: the overlay buffer a POST_VIEW handler draws into is sRGB-encoded (a value of 0.5
# shows as 185 of 255 in a Blender 4.3 window), so the display gets the table's value.
VERTEX_SOURCE = """
void main()
{
  uv_interp = texCoord;
  albedo_interp = albedo;
  emission_interp = emission;
  gl_Position = ModelViewProjectionMatrix * vec4(pos, 1.0);
}
"""
FRAGMENT_SOURCE = """
vec3 node(ivec3 n)
{
  return texelFetch(lut, ivec2(n.x + SIZE * n.y, n.z), 0).rgb;
}

vec3 view_transform(vec3 radiance)
{
  vec3 u = clamp(log2(max(radiance * exposure_scale, 0.0) / OFFSET + 1.0) / RANGE, 0.0, 1.0) * float(SIZE - 1);
  ivec3 low = min(ivec3(u), ivec3(SIZE - 2));
  vec3 f = u - vec3(low);
  vec3 x00 = mix(node(low), node(low + ivec3(1, 0, 0)), f.x);
  vec3 x10 = mix(node(low + ivec3(0, 1, 0)), node(low + ivec3(1, 1, 0)), f.x);
  vec3 x01 = mix(node(low + ivec3(0, 0, 1)), node(low + ivec3(1, 0, 1)), f.x);
  vec3 x11 = mix(node(low + ivec3(0, 1, 1)), node(low + ivec3(1, 1, 1)), f.x);
  return mix(mix(x00, x10, f.y), mix(x01, x11, f.y), f.z);
}

vec3 srgb_decode(vec3 code)
{
  vec3 c = clamp(code, 0.0, 1.0);
  return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(0.04045, c));
}

void main()
{
  vec4 texel = texture(image, uv_interp);
  fragColor = vec4(srgb_decode(view_transform(albedo_interp * texel.rgb + emission_interp)), texel.a);
}
"""


def fragment_source() -> str:
    """The fragment shader with the colour table's constants (view_lut.py) written in."""
    constants = (f"#define SIZE {view_lut.SIZE}\n#define OFFSET {view_lut.OFFSET!r}\n"
                 f"#define RANGE {view_lut.RANGE!r}\n")
    return constants + FRAGMENT_SOURCE


def texel_values(light: np.ndarray) -> np.ndarray:
    """A lightmap's texels as the preview's texture holds them: finite, non-negative, at most TEXEL_MAX."""
    return np.clip(np.nan_to_num(light, nan=0.0, posinf=TEXEL_MAX, neginf=0.0), 0.0, TEXEL_MAX)


def make_frame(surfaces: Surfaces, lightmaps: list, phase: str, number: int, previous: Frame | None = None) -> Frame:
    """The preview lightmaps (one per engine surface, or None) as a frame to draw. UVs equal to the
    previous frame's are that frame's own arrays, so the draw handler keeps its vertex buffers."""
    layers = []
    old = previous.layers if previous is not None else []
    for index, lightmap in enumerate(lightmaps):
        if lightmap is None:
            continue
        corners = surfaces.corners[index]
        uv = lightmap.uv[surfaces.patch_of_tri[index][:, None], surfaces.slots[index]].reshape(-1, 2).astype(np.float32)
        before = next((layer for layer in old if layer.corners is corners), None)
        if before is not None and np.array_equal(before.uv, uv):
            uv = before.uv
        pixels = lightmap.pixels
        image, covered = dilate(pixels[..., :3], pixels[..., 3] > 0, GROW_TEXELS)
        rgba = np.empty(image.shape[:2] + (4,), dtype=np.float32)
        rgba[..., :3] = texel_values(image)
        rgba[..., 3] = covered
        layers.append(Layer(index, corners, surfaces.albedo[index], surfaces.emission[index], uv, rgba.ravel(),
                            lightmap.width, lightmap.height))
    return Frame(layers, phase, number)


_frame: Frame | None = None
_gpu: dict = {}  # what the draw handler made from the frame: its number, textures and batches
_handle = None
# The viewport colour managements' tables (view_lut.py) for this bake, by kind, made in the main
# thread (save_render cannot run while drawing), and what they were made from.
_tables: dict[str, np.ndarray] = {}
_tables_of: tuple | None = None
_wanted: set[str] = set()  # kinds a viewport drew without a table for
_drawn = [0]  # how many times a viewport has drawn a frame


def show(frame: Frame | None) -> None:
    """Draw this frame from now on (None: no preview)."""
    global _frame, _tables_of
    _frame = frame
    if frame is None:
        _gpu.clear()
        _tables.clear()
        _wanted.clear()
        _tables_of = None
    _redraw()


def prepare(scene) -> None:
    """Main thread: make the colour tables the open 3D viewports show the scene through, again when
    the scene's colour management changed (a few hundredths of a second each)."""
    global _tables_of
    made_of = view_lut.signature(scene)
    if made_of != _tables_of:
        _tables.clear()
        _gpu.pop("luts", None)
        _tables_of = made_of
    window_manager = bpy.context.window_manager if bpy.context else None
    kinds = set(_wanted)
    for window in (window_manager.windows if window_manager else []):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                kinds.add(view_lut.kind_of(scene, area.spaces.active.shading))
    missing = kinds - set(_tables)
    for kind in sorted(missing):
        try:
            _tables[kind] = view_lut.table(scene, kind)
        except (RuntimeError, OSError, ValueError, TypeError):  # no colour management to read: Standard's curve
            log.exception("the preview's colour table could not be made; it shows Standard's curve")
            _tables[kind] = view_lut.srgb_encode(view_lut.lattice())
    _wanted.clear()
    if missing:
        _gpu.pop("luts", None)
        _redraw()


def clear() -> None:
    show(None)


def draws() -> int:
    """How many times a viewport has drawn a preview frame so far (to tell that one has drawn since)."""
    return _drawn[0]


def current() -> Frame | None:
    return _frame


def _redraw() -> None:
    window_manager = bpy.context.window_manager if bpy.context else None
    for window in (window_manager.windows if window_manager else []):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _shader():
    import gpu

    shader = _gpu.get("shader")
    if shader is None:
        interface = gpu.types.GPUStageInterfaceInfo("radiosity_preview_interface")
        interface.smooth("VEC2", "uv_interp")
        interface.smooth("VEC3", "albedo_interp")
        interface.smooth("VEC3", "emission_interp")
        info = gpu.types.GPUShaderCreateInfo()
        info.push_constant("MAT4", "ModelViewProjectionMatrix")
        info.push_constant("FLOAT", "exposure_scale")
        info.sampler(0, "FLOAT_2D", "image")
        info.sampler(1, "FLOAT_2D", "lut")
        for slot, (kind, name) in enumerate((("VEC3", "pos"), ("VEC2", "texCoord"), ("VEC3", "albedo"),
                                             ("VEC3", "emission"))):
            info.vertex_in(slot, kind, name)
        info.vertex_out(interface)
        info.fragment_out(0, "VEC4", "fragColor")
        info.vertex_source(VERTEX_SOURCE)
        info.fragment_source(fragment_source())
        shader = _gpu["shader"] = gpu.shader.create_from_info(info)
    return shader


def _upload(frame: Frame) -> None:
    """GPU textures and batches for the frame, keeping the batches of layers whose UVs are unchanged."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    shader = _shader()
    batches = _gpu.get("batches", [])
    kept, textures = [], []
    for layer in frame.layers:
        batch = next((b for corners, uv, b in batches if corners is layer.corners and uv is layer.uv), None)
        if batch is None:
            batch = batch_for_shader(shader, "TRIS", {"pos": layer.corners, "texCoord": layer.uv,
                                                      "albedo": layer.albedo, "emission": layer.emission})
        kept.append((layer.corners, layer.uv, batch))
        data = gpu.types.Buffer("FLOAT", layer.pixels.size, layer.pixels)
        textures.append((gpu.types.GPUTexture((layer.width, layer.height), format="RGBA16F", data=data), batch))
    _gpu.update(number=frame.number, batches=kept, layers=textures)


def towards_eye(share: float = DEPTH_NUDGE):
    """In a viewport's draw handler: the view-space matrix that moves what is drawn this share of
    the way towards the eye, so that it wins the depth test against the surface it lies on."""
    from mathutils import Matrix

    region = bpy.context.region_data
    if region is None or region.is_perspective:
        return Matrix.Diagonal((1 - share, 1 - share, 1 - share, 1))
    return Matrix.Translation((0.0, 0.0, share * bpy.context.space_data.clip_end))


def _lut(kind: str):
    """The GPU texture of a colour table: the lattice unrolled, (SIZE^2) x SIZE texels, RGBA32F."""
    import gpu

    luts = _gpu.setdefault("luts", {})
    if kind not in luts:
        table = _tables[kind]
        rgba = np.ones((len(table), 4), dtype=np.float32)
        rgba[:, :3] = table
        data = gpu.types.Buffer("FLOAT", rgba.size, rgba.ravel())
        luts[kind] = gpu.types.GPUTexture((view_lut.SIZE ** 2, view_lut.SIZE), format="RGBA32F", data=data)
    return luts[kind]


def _draw() -> None:
    frame = _frame
    if frame is None or not frame.layers:
        return
    import gpu

    scene = bpy.context.scene
    kind = view_lut.kind_of(scene, bpy.context.space_data.shading)
    if kind not in _tables:  # this viewport's shading changed: the next tick makes its table
        _wanted.add(kind)
        return
    if _gpu.get("number") != frame.number:
        _upload(frame)
    shader = _gpu["shader"]
    lut = _lut(kind)
    gpu.state.depth_test_set("LESS_EQUAL")  # against the meshes' own depth: what they hide stays hidden
    gpu.state.depth_mask_set(False)
    gpu.state.blend_set("ALPHA")
    with gpu.matrix.push_pop():
        gpu.matrix.load_matrix(towards_eye() @ gpu.matrix.get_model_view_matrix())
        for texture, batch in _gpu["layers"]:
            shader.bind()
            shader.uniform_float("exposure_scale", view_lut.exposure_scale(scene, kind))
            shader.uniform_sampler("image", texture)
            shader.uniform_sampler("lut", lut)
            batch.draw(shader)
    gpu.state.blend_set("NONE")
    gpu.state.depth_mask_set(True)
    gpu.state.depth_test_set("NONE")
    _drawn[0] += 1


def register() -> None:
    global _handle
    if not bpy.app.background and _handle is None:
        _handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), "WINDOW", "POST_VIEW")


def unregister() -> None:
    global _handle, _frame
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    _frame = None
    _gpu.clear()
    _tables.clear()
