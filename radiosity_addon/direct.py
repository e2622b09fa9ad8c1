"""Direct light from lamps and from a uniform sky, as irradiance at every VPL.

Lamps and the sky are not surfaces: they shoot once, before any VPL, with visibility at full
receiver resolution (one ray per receiver and lamp sample), and receive nothing. What they deliver,
times each VPL's reflectance, becomes that VPL's initial unshot radiosity, so the progressive solve
carries it on. Sampling is stratified and seeded: the same scene always gives the same answer.
"""
from __future__ import annotations

import numpy as np

from .form_factors import point_polygon
from .geometry import tangent_frame
from .scene import Lamp
from .visibility import Visibility

SOFT_SAMPLES = 64  # shadow samples over a lamp with a radius, a sun with an angle, or an area lamp
SKY_SAMPLES = 64  # cosine-weighted directions per VPL for the sky
ROUND_SHAPE_SIDES = 48  # disk and ellipse lamps as polygons for the exact factor


def _stratified_square(count: int, seed: int) -> np.ndarray:
    """(count, 2) jittered points in [0, 1)^2, one per cell of a near-square grid."""
    rows = int(np.floor(np.sqrt(count)))
    cols = int(np.ceil(count / rows))
    rng = np.random.default_rng(seed)
    cells = np.stack(np.meshgrid(np.arange(cols), np.arange(rows), indexing="xy"), axis=-1).reshape(-1, 2)[:count]
    return (cells + rng.random((count, 2))) / np.array([cols, rows])


def area_lamp_polygon(lamp: Lamp) -> np.ndarray:
    """(K, 3) outline of an area lamp, counter-clockwise seen from its emitting side."""
    u = lamp.axis_u
    v = np.cross(lamp.direction, u)
    sx, sy = lamp.size if lamp.shape in ("rectangle", "ellipse") else (lamp.size[0], lamp.size[0])
    if lamp.shape in ("square", "rectangle"):
        local = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]) * [sx, sy]
    else:
        angle = np.linspace(0.0, 2 * np.pi, ROUND_SHAPE_SIDES, endpoint=False)
        local = 0.5 * np.stack([np.cos(angle) * sx, np.sin(angle) * sy], axis=1)
    return lamp.position + local[:, :1] * u + local[:, 1:] * v


def area_lamp_area(lamp: Lamp) -> float:
    sx, sy = lamp.size if lamp.shape in ("rectangle", "ellipse") else (lamp.size[0], lamp.size[0])
    return float(sx * sy * (np.pi / 4 if lamp.shape in ("disk", "ellipse") else 1.0))


def _spot_mask(lamp: Lamp, towards: np.ndarray) -> np.ndarray:
    """Blender's spot cone: full inside, zero outside, a smoothstep over the blend band."""
    if lamp.kind != "spot":
        return np.ones(len(towards))
    cos_axis = towards @ lamp.direction
    cos_edge = np.cos(0.5 * lamp.spot_size)
    band = (1.0 - cos_edge) * lamp.spot_blend
    if band <= 0:
        return (cos_axis > cos_edge).astype(np.float64)
    t = np.clip((cos_axis - cos_edge) / band, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def lamp_irradiance(lamp: Lamp, points: np.ndarray, normals: np.ndarray, visibility: Visibility | None, seed: int = 0) -> np.ndarray:
    """(N, 3) irradiance (W/m^2) the lamp delivers to front-facing points, shadows included."""
    count = len(points)
    total = np.zeros(count)
    if lamp.kind in ("point", "spot"):
        # A lamp with a radius is a uniformly emitting sphere: wherever it is wholly above the
        # receiver's horizon its irradiance is exactly that of a point at its centre (Lambert). With
        # soft falloff it is a Lambertian disc facing the receiver, radiance I / (pi r^2): a cone of
        # half-angle atan(r / d) gives pi L sin^2 cos = I cos / (d^2 + r^2). Either way the shadow
        # is the share of that disc, as seen from the receiver, that the receiver sees.
        offset = lamp.position - points
        distance2 = np.einsum("nd,nd->n", offset, offset)
        towards = offset / np.sqrt(distance2)[:, None]
        cosine = np.einsum("nd,nd->n", towards, normals)
        falloff = distance2 + (lamp.radius**2 if lamp.soft_falloff else 0.0)
        total = lamp.power / (4.0 * np.pi) * np.clip(cosine, 0.0, None) / falloff * _spot_mask(lamp, -towards)
        if lamp.radius > 0 and visibility is not None:
            total = total * _visible_fraction_of_sphere(lamp, points, normals, towards, total > 0, visibility, seed)
        else:
            total = _shadowed(total, points, normals, np.broadcast_to(lamp.position, points.shape), visibility)
    elif lamp.kind == "sun":
        directions = [-lamp.direction]
        if lamp.radius > 0:
            u, v = tangent_frame(-lamp.direction)
            square = _stratified_square(SOFT_SAMPLES, seed)
            cos_max = np.cos(lamp.radius)
            cos_t = 1.0 - square[:, 0] * (1.0 - cos_max)
            sin_t = np.sqrt(1.0 - cos_t * cos_t)
            phi = 2.0 * np.pi * square[:, 1]
            directions = (cos_t[:, None] * -lamp.direction + sin_t[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
        for direction in directions:
            value = lamp.power * np.clip(normals @ direction, 0.0, None)
            far = points + direction * (visibility.diagonal * 4.0 if visibility is not None else 1.0)
            value = _shadowed(value, points, normals, far, visibility)
            total += value / len(directions)
    elif lamp.kind == "area":
        polygon = area_lamp_polygon(lamp)
        radiance = lamp.power / (np.pi * area_lamp_area(lamp))
        in_front = (points - lamp.position) @ lamp.direction > 0
        exact = np.zeros(count)
        if in_front.any():
            exact[in_front] = np.pi * radiance * point_polygon(points[in_front], normals[in_front], polygon)
        total = exact
        if visibility is not None and in_front.any():
            total = exact * _visible_fraction_of_area(lamp, points, normals, visibility, seed)
    else:
        raise ValueError(f"lamp '{lamp.name}' has unknown kind {lamp.kind!r}")
    return total[:, None] * lamp.colour[None, :]


def _shadowed(value: np.ndarray, points: np.ndarray, normals: np.ndarray, sources: np.ndarray, visibility: Visibility | None) -> np.ndarray:
    """Zero where the segment from each point to its source is blocked (only where value > 0)."""
    lit = np.flatnonzero(value > 0)
    if visibility is None or not len(lit):
        return value
    seen = visibility.visible(points[lit], normals[lit], sources[lit], np.zeros((len(lit), 3)))
    value = value.copy()
    value[lit[~seen]] = 0.0
    return value


def _visible_fraction_of_sphere(lamp: Lamp, points: np.ndarray, normals: np.ndarray, towards: np.ndarray,
                                lit: np.ndarray, visibility: Visibility, seed: int) -> np.ndarray:
    """Share of a spherical lamp's disc, seen from each lit point, that the point sees: stratified
    area-uniform samples on the disc through the lamp's centre facing the point."""
    fraction = np.ones(len(points))
    index = np.flatnonzero(lit)
    if not len(index):
        return fraction
    axis = towards[index]
    u, v = tangent_frame(axis)
    square = _stratified_square(SOFT_SAMPLES, seed)
    radius = lamp.radius * np.sqrt(square[:, 0])
    angle = 2 * np.pi * square[:, 1]
    seen = np.zeros(len(index))
    for r, a in zip(radius, angle):
        sample = lamp.position + r * (np.cos(a) * u + np.sin(a) * v)
        seen += visibility.visible(points[index], normals[index], sample, np.zeros((len(index), 3)))
    fraction[index] = seen / len(radius)
    return fraction


def _visible_fraction_of_area(lamp: Lamp, points: np.ndarray, normals: np.ndarray, visibility: Visibility, seed: int) -> np.ndarray:
    """Share of an area lamp's unoccluded contribution that each point sees, estimated with
    stratified samples on the lamp weighted by their kernel cos cos / d^2."""
    u = lamp.axis_u
    v = np.cross(lamp.direction, u)
    round_shape = lamp.shape in ("disk", "ellipse")
    sx, sy = lamp.size if lamp.shape in ("rectangle", "ellipse") else (lamp.size[0], lamp.size[0])
    square = _stratified_square(SOFT_SAMPLES, seed)
    if round_shape:  # concentric-free polar map: area-uniform on the ellipse
        radius = np.sqrt(square[:, 0])
        angle = 2 * np.pi * square[:, 1]
        local = 0.5 * np.stack([radius * np.cos(angle) * sx, radius * np.sin(angle) * sy], axis=1)
    else:
        local = (square - 0.5) * [sx, sy]
    samples = lamp.position + local[:, :1] * u + local[:, 1:] * v
    weight_sum = np.zeros(len(points))
    seen_sum = np.zeros(len(points))
    for sample in samples:
        offset = sample - points
        distance2 = np.einsum("nd,nd->n", offset, offset)
        towards = offset / np.sqrt(distance2)[:, None]
        weight = np.clip(np.einsum("nd,nd->n", towards, normals), 0, None) * np.clip(-towards @ lamp.direction, 0, None) / distance2
        weight_sum += weight
        seen_sum += _shadowed(weight, points, normals, np.broadcast_to(sample, points.shape), visibility)
    return np.where(weight_sum > 0, seen_sum / np.where(weight_sum > 0, weight_sum, 1.0), 1.0)


def sky_irradiance(sky: np.ndarray, points: np.ndarray, normals: np.ndarray, visibility: Visibility | None, seed: int = 0) -> np.ndarray:
    """(N, 3) irradiance from a uniform sky of radiance `sky` at infinity: pi L times the
    cosine-weighted share of directions that escape the scene (stratified, the same for every VPL
    up to its own frame)."""
    if visibility is None:
        return np.pi * np.broadcast_to(sky, (len(points), 3)).copy()
    square = _stratified_square(SKY_SAMPLES, seed)
    radius = np.sqrt(square[:, 0])
    phi = 2 * np.pi * square[:, 1]
    local = np.stack([radius * np.cos(phi), radius * np.sin(phi), np.sqrt(np.clip(1 - square[:, 0], 0, None))], axis=1)
    tangent, bitangent = tangent_frame(normals)
    reach = visibility.diagonal * 4.0
    escaped = np.zeros(len(points))
    for x, y, z in local:
        direction = x * tangent + y * bitangent + z * normals
        escaped += visibility.visible(points, normals, points + reach * direction, np.zeros_like(points))
    return np.pi * (escaped / len(local))[:, None] * sky[None, :]
