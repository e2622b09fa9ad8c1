"""Render-space comparison: a baked scene rendered through its lightmaps against Cycles path tracing the
same scene from the same camera, judged per pixel as an artist sees it. Runs inside the bpy module.

    from bench.render_compare import compare_renders, side_by_side
    result = compare_renders(bpy.context.scene, samples=256)      # after a bake
    side_by_side(result, "docs/picture.png", title="...")
    result.figures  # the numbers, a dict

Ours: the scene as baked, `View = Baked`: each baked material shows its lightmap (the extension's own
wiring), rendered by Cycles. Cycles: the same file in `View = Original` (each material's own
shading, as before the bake), path traced with the bounce limits and clamps lifted (REFERENCE_LIGHT_PATHS),
no denoising, no adaptive sampling, twice with two seeds.

Diffuse only (the default): both renders see every Principled BSDF made purely diffuse with the
bake's albedo rule, base colour x (1 - metallic) x (1 - transmission), a Lambertian Diffuse BSDF
(textures kept: the same feeds) plus its emission, and no other lobe (`diffuse_only`). The bake's
specular copies in the baked materials are Principled BSDFs whose diffuse share is zero (a black
base, or metallic or transmission 1), so the same rule takes them out of ours: ours is then the
lightmap's light alone. Normal and bump maps are left out of the reference by default, as the bake
leaves them out (`normal_maps=True` keeps them). Other shader nodes are kept as they are.
With `whole_materials=True` nothing is made diffuse: ours is the bake with its materials' specular
response, Cycles the scene as the artist shaded it.

Figures, over the pixels every render covers (film transparent, alpha above 0.999), in luminance
(Rec. 709 weights), the reference R being the mean of the two seeds:
- rmse: sqrt(mean((ours - R)^2)) / mean(R);
- mean_ratio: mean(ours) / mean(R);
- off_share: the share of pixels where |ours - R| > 25% of max(R, 1% of mean(R)) (the floor keeps
  pixels black in both from counting);
- edge_rmse: the RMSE over the shadow-edge and contact pixels over their own mean of R: pixels that
  differ by more than 15% from the mean of their 9 x 9 neighbourhood (covered pixels only), in R and
  in each seed alone (so that noise does not pick pixels; report edge_share to see how many);
- noise: the same figures for one seed against R. Seed A - R = (A - B) / 2 has the distribution of
  the truth's error against R, so these are what a noise-free perfect bake would score; the squared
  RMSEs add: rmse^2 = bake error^2 + noise^2 + ours' own noise^2 (ours_noise, from ours' two seeds).
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass, field

import bpy
import numpy as np

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
OFF_BY = 0.25  # a pixel is "off" beyond this relative difference
OFF_FLOOR = 0.01  # ... of max(R, this share of mean R)
EDGE_CONTRAST = 0.15  # a shadow-edge or contact pixel differs from its neighbourhood's mean by more
EDGE_WINDOW = 9  # the neighbourhood's side in pixels
COVERED = 0.999  # alpha above which a pixel is all surface

# Cycles as a reference: bounce limits far past where Russian roulette ends paths (unbiased), no clamp.
REFERENCE_LIGHT_PATHS = dict(max_bounces=1024, diffuse_bounces=1024, glossy_bounces=1024, transmission_bounces=1024,
                             transparent_max_bounces=1024, volume_bounces=0, sample_clamp_direct=0.0,
                             sample_clamp_indirect=0.0, blur_glossy=0.0, caustics_reflective=True,
                             caustics_refractive=True, use_denoising=False, use_adaptive_sampling=False)


# --- figures ----------------------------------------------------------------------------------------


def luminance(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(rgb, dtype=np.float64)[..., :3] @ LUMINANCE


def neighbourhood_mean(values: np.ndarray, mask: np.ndarray, size: int = EDGE_WINDOW) -> np.ndarray:
    """Mean of `values` over the covered pixels of each pixel's size x size window (NaN where none)."""
    half = size // 2

    def box(image: np.ndarray) -> np.ndarray:
        padded = np.pad(image, half + 1)[:-1, :-1]  # a zero row and column first, for the differences
        summed = padded.cumsum(axis=0).cumsum(axis=1)
        h, w = image.shape
        return (summed[size:size + h, size:size + w] - summed[:h, size:size + w]
                - summed[size:size + h, :w] + summed[:h, :w])

    weights = box(mask.astype(np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        return box(np.where(mask, values, 0.0)) / weights


def edge_pixels(reference: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Covered pixels that differ by more than EDGE_CONTRAST from their neighbourhood's mean."""
    around = neighbourhood_mean(reference, mask)
    with np.errstate(invalid="ignore"):
        return mask & (np.abs(reference - around) > EDGE_CONTRAST * around)


def figures(ours: np.ndarray, reference: np.ndarray, mask: np.ndarray, edges: np.ndarray) -> dict:
    """The four pixel figures of luminance images `ours` against `reference` (see the module's doc)."""
    o, r = ours[mask], reference[mask]
    mean = float(r.mean())
    off = np.abs(o - r) > OFF_BY * np.maximum(r, OFF_FLOOR * mean)
    e_o, e_r = ours[edges], reference[edges]
    return {"rmse": float(np.sqrt(np.mean((o - r) ** 2)) / mean), "mean_ratio": float(o.mean() / mean),
            "off_share": float(off.mean()),
            "edge_rmse": float(np.sqrt(np.mean((e_o - e_r) ** 2)) / e_r.mean()) if edges.any() else float("nan")}


def compare(ours: list[np.ndarray], first: np.ndarray, second: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray]:
    """Figures of ours (one or two RGBA renders, averaged) against Cycles' two seeds (RGBA): returns
    the figures, the covered mask and the edge mask."""
    mask = (first[..., 3] > COVERED) & (second[..., 3] > COVERED)
    for image in ours:
        mask &= image[..., 3] > COVERED
    a, b = luminance(first), luminance(second)
    reference = 0.5 * (a + b)
    edges = edge_pixels(reference, mask) & edge_pixels(a, mask) & edge_pixels(b, mask)
    lum = [luminance(image) for image in ours]
    mine = np.mean(lum, axis=0)
    out = dict(figures(mine, reference, mask, edges), pixels=int(mask.sum()), edge_pixels=int(edges.sum()),
               edge_share=float(edges.sum() / max(mask.sum(), 1)), noise=figures(a, reference, mask, edges))
    if len(lum) == 2:
        out["ours_noise"] = figures(lum[0], mine, mask, edges)
    return out, mask, edges


# --- materials made diffuse -------------------------------------------------------------------------


def _input(node: bpy.types.Node, *names: str) -> bpy.types.NodeSocket | None:
    return next((node.inputs[n] for n in names if n in node.inputs), None)


def _feed(tree: bpy.types.NodeTree, source: bpy.types.NodeSocket | None, target: bpy.types.NodeSocket, default) -> None:
    """Give `target` what feeds `source` (its link or its value)."""
    if source is not None and source.is_linked:
        tree.links.new(source.links[0].from_socket, target)
        return
    value = source.default_value if source is not None else default
    if isinstance(value, (int, float)):
        target.default_value = float(value)
    else:
        target.default_value = tuple(value)[:len(target.default_value)]


def _diffuse_copy(tree: bpy.types.NodeTree, bsdf: bpy.types.Node, normal_maps: bool, added: list) -> bpy.types.NodeSocket:
    """Nodes that shade like `bsdf` made diffuse by the albedo rule, plus its emission; their output."""
    def node(kind: str) -> bpy.types.Node:
        made = tree.nodes.new(kind)
        made.location = bsdf.location.x, bsdf.location.y - 300
        added.append(made)
        return made

    kept = []
    for name in ("Metallic", "Transmission Weight", "Transmission"):
        socket = _input(bsdf, name)
        if socket is not None and (socket.is_linked or socket.default_value > 0):
            share = node("ShaderNodeMath")
            share.operation, share.use_clamp = "SUBTRACT", True
            share.inputs[0].default_value = 1.0
            _feed(tree, socket, share.inputs[1], 0.0)
            kept.append(share.outputs[0])
    diffuse = node("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Roughness"].default_value = 0.0
    if normal_maps:
        _feed(tree, _input(bsdf, "Normal"), diffuse.inputs["Normal"], (0.0, 0.0, 0.0))
    if kept:
        factor = kept[0]
        if len(kept) == 2:
            both = node("ShaderNodeMath")
            both.operation = "MULTIPLY"
            tree.links.new(kept[0], both.inputs[0])
            tree.links.new(kept[1], both.inputs[1])
            factor = both.outputs[0]
        albedo = node("ShaderNodeVectorMath")
        albedo.operation = "SCALE"
        _feed(tree, bsdf.inputs["Base Color"], albedo.inputs[0], (0.8, 0.8, 0.8))
        tree.links.new(factor, albedo.inputs["Scale"])
        tree.links.new(albedo.outputs[0], diffuse.inputs["Color"])
    else:
        _feed(tree, bsdf.inputs["Base Color"], diffuse.inputs["Color"], (0.8, 0.8, 0.8, 1.0))
    shader = diffuse.outputs[0]
    strength = _input(bsdf, "Emission Strength")
    colour = _input(bsdf, "Emission Color", "Emission")
    if strength is not None and colour is not None and (strength.is_linked or strength.default_value > 0):
        emission = node("ShaderNodeEmission")
        _feed(tree, colour, emission.inputs["Color"], (0.0, 0.0, 0.0, 1.0))
        _feed(tree, strength, emission.inputs["Strength"], 0.0)
        add = node("ShaderNodeAddShader")
        tree.links.new(shader, add.inputs[0])
        tree.links.new(emission.outputs[0], add.inputs[1])
        shader = add.outputs[0]
    return shader


def _shader_trees() -> list[bpy.types.NodeTree]:
    trees = [m.node_tree for m in bpy.data.materials if m.node_tree is not None and m.library is None]
    return trees + [g for g in bpy.data.node_groups if g.bl_idname == "ShaderNodeTree" and g.library is None]


@contextlib.contextmanager
def diffuse_only(normal_maps: bool = False):
    """Every Principled BSDF of the file (in materials and in shader node groups) shades as a Lambertian
    Diffuse BSDF of colour base x (1 - metallic) x (1 - transmission), plus its emission, while the
    block runs; then every node and link is as it was."""
    added: list[tuple[bpy.types.NodeTree, list]] = []
    relinked: list[tuple[bpy.types.NodeTree, bpy.types.NodeSocket, list]] = []
    try:
        for tree in _shader_trees():
            for bsdf in [n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"]:
                targets = [link.to_socket for link in bsdf.outputs[0].links]
                if not targets:
                    continue
                nodes: list = []
                added.append((tree, nodes))
                shader = _diffuse_copy(tree, bsdf, normal_maps, nodes)
                relinked.append((tree, bsdf.outputs[0], targets))
                for target in targets:
                    tree.links.new(shader, target)
        yield
    finally:
        for tree, nodes in added:
            for made in nodes:
                tree.nodes.remove(made)
        for tree, source, targets in relinked:
            for target in targets:
                tree.links.new(source, target)


# --- rendering ----------------------------------------------------------------------------------------


@contextlib.contextmanager
def _settings(*changes: tuple[object, dict]):
    """Set attributes on objects for the block's length, then put the old values back."""
    saved = []
    try:
        for owner, values in changes:
            for name, value in values.items():
                if hasattr(owner, name):
                    saved.append((owner, name, getattr(owner, name)))
                    setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in reversed(saved):
            setattr(owner, name, value)


def render(scene: bpy.types.Scene, samples: int, seed: int, size: tuple[int, int] | None = None,
           view: str | None = None) -> np.ndarray:
    """(h, w, 4) float64 scene-linear RGBA of a Cycles render of the scene's camera, row 0 at the
    bottom, with the reference's light paths; `view` sets the extension's Baked / Original view."""
    width, height = size or (scene.render.resolution_x * scene.render.resolution_percentage // 100,
                             scene.render.resolution_y * scene.render.resolution_percentage // 100)
    with tempfile.TemporaryDirectory(prefix="render_compare_") as folder:
        path = os.path.join(folder, "render.exr")
        props = getattr(scene, "radiosity", None)
        views = [(props, {"view": view})] if view is not None and props is not None else []
        with _settings((scene.render, dict(engine="CYCLES", resolution_x=width, resolution_y=height,
                                           resolution_percentage=100, film_transparent=True, filepath=path,
                                           use_file_extension=False)),
                       (scene.render.image_settings, dict(file_format="OPEN_EXR", color_depth="32", color_mode="RGBA")),
                       (scene.view_settings, dict(view_transform="Standard", look="None", exposure=0.0, gamma=1.0)),
                       (scene.cycles, dict(device="CPU", samples=samples, seed=seed, **REFERENCE_LIGHT_PATHS)),
                       *views):
            bpy.ops.render.render(write_still=True, scene=scene.name)
        image = bpy.data.images.load(path)
        try:
            values = np.empty(width * height * 4, dtype=np.float32)
            image.pixels.foreach_get(values)
        finally:
            bpy.data.images.remove(image)
    values = np.nan_to_num(values.reshape(height, width, 4).astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    return values


@dataclass
class RenderComparison:
    """What compare_renders measured: the figures (a plain dict), and the images they came from."""

    figures: dict
    ours: np.ndarray  # (h, w, 4), the mean of ours' renders
    reference: np.ndarray  # (h, w, 4), the mean of Cycles' two seeds
    mask: np.ndarray
    edges: np.ndarray
    seconds: dict = field(default_factory=dict)


def compare_renders(scene: bpy.types.Scene, samples: int, ours_samples: int = 16, size: tuple[int, int] | None = None,
                    whole_materials: bool = False, normal_maps: bool = False, seeds: tuple[int, int] = (1, 2),
                    reference_cache: str | None = None) -> RenderComparison:
    """Ours (View = Baked, two seeds of `ours_samples`) against Cycles (View = Original, two seeds of
    `samples`) from the scene's camera, diffuse only unless `whole_materials`. `reference_cache`: a
    path prefix under which Cycles' renders are kept (.npy per seed) and read back on the next run
    of the same scene and settings (the reference does not depend on the bake)."""
    import time

    if scene.camera is None:
        raise ValueError(f"scene '{scene.name}' has no camera to render from")
    made = contextlib.nullcontext() if whole_materials else diffuse_only(normal_maps)
    seconds = {}
    with made:
        start = time.perf_counter()
        ours = [render(scene, ours_samples, seed, size, view="BAKED") for seed in seeds]
        seconds["ours"] = (time.perf_counter() - start) / len(seeds)
        start = time.perf_counter()
        first, second = (_reference(scene, samples, seed, size, reference_cache) for seed in seeds)
        seconds["cycles"] = (time.perf_counter() - start) / 2
    result, mask, edges = compare(ours, first, second)
    result.update(samples=samples, ours_samples=ours_samples, whole_materials=whole_materials,
                  size=list(first.shape[1::-1]), seconds=seconds)
    return RenderComparison(result, np.mean(ours, axis=0), 0.5 * (first + second), mask, edges, seconds)


def _reference(scene: bpy.types.Scene, samples: int, seed: int, size: tuple[int, int] | None, cache: str | None) -> np.ndarray:
    """Cycles' render (View = Original) of one seed, from `cache` when a run kept it there."""
    if cache is None:
        return render(scene, samples, seed, size, view="ORIGINAL")
    path = f"{cache}_{samples}spp_{'x'.join(map(str, size)) if size else 'scene'}_seed{seed}.npy"
    if os.path.exists(path):
        return np.load(path)
    image = render(scene, samples, seed, size, view="ORIGINAL")
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    np.save(path, image)
    return image


# --- the picture --------------------------------------------------------------------------------------


def _display(rgb: np.ndarray, scale: float) -> np.ndarray:
    """Scene-linear RGB -> sRGB-encoded display values (the Standard view), top row first."""
    x = np.clip(rgb[..., :3] * scale, 0.0, 1.0)
    encoded = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    return encoded[::-1]


def side_by_side(result: RenderComparison, path: str, title: str = "", left: str = "ours (baked lightmaps)",
                 right: str = "Cycles path tracing", exposure: float | None = None) -> None:
    """Write ours | Cycles | the error map (ours / Cycles - 1 per pixel, with its legend) to a PNG.
    Both renders share one exposure: the reference's 99th percentile of luminance at 0.9 unless given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref_l, ours_l = luminance(result.reference), luminance(result.ours)
    if exposure is None:
        top = float(np.percentile(ref_l[result.mask], 99)) if result.mask.any() else 1.0
        scale = 0.9 / top if top > 0 else 1.0
    else:
        scale = 2.0 ** exposure
    with np.errstate(invalid="ignore", divide="ignore"):
        error = np.where(result.mask, ours_l / np.maximum(ref_l, OFF_FLOOR * ref_l[result.mask].mean()) - 1.0, np.nan)
    h, w = ref_l.shape
    figure, axes = plt.subplots(1, 3, figsize=(3 * w / 100 + 1.2, h / 100 + 0.9), dpi=100,
                                gridspec_kw=dict(width_ratios=[1, 1, 1.12]))
    f = result.figures
    for axis, image, label in ((axes[0], result.ours, left), (axes[1], result.reference, right)):
        axis.imshow(_display(image, scale), interpolation="nearest")
        axis.set_title(label, fontsize=9)
    shown = axes[2].imshow(error[::-1], cmap="RdBu_r", vmin=-0.5, vmax=0.5, interpolation="nearest")
    axes[2].set_title(f"ours / Cycles - 1 (RMSE {100 * f['rmse']:.1f}%, edges {100 * f['edge_rmse']:.1f}%)", fontsize=9)
    bar = figure.colorbar(shown, ax=axes[2], fraction=0.046, pad=0.02, ticks=[-0.5, -0.25, 0, 0.25, 0.5])
    bar.ax.set_yticklabels(["-50%", "-25%", "0", "+25%", "+50%"], fontsize=8)
    for axis in axes:
        axis.set_xticks([])
        axis.set_yticks([])
    noise = f["noise"]
    figure.suptitle((title + "\n" if title else "") +
                    f"mean ratio {f['mean_ratio']:.3f}, {100 * f['off_share']:.1f}% of pixels > 25% off; "
                    f"Cycles' noise: RMSE {100 * noise['rmse']:.1f}%, edges {100 * noise['edge_rmse']:.1f}% "
                    f"({f['samples']} spp)", fontsize=9)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
