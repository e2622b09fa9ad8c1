"""Direct light from lamps, a uniform sky and emitting surfaces, as irradiance at receiving points.

Lamps and the sky are not surfaces: they shoot once, before any element, with visibility at full
receiver resolution (one ray per receiver and lamp sample), and receive nothing. What they deliver,
times each element's reflectance, becomes that element's initial unshot radiosity, so the progressive solve
carries it on. Emitting surfaces light lightmap texels the same way when the light is solved on
coarser elements: Lambert's exact factor to each emitting polygon, times the share of it a texel
sees. Sampling is stratified and seeded: the same scene always gives the same answer.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import clip_polygons, polygon_centroid_3d, tangent_frame
from ..scene import Lamp
from .form_factors import point_polygon
from .visibility import Visibility

SOFT_SAMPLES = 64  # shadow samples over a lamp with a radius, a sun with an angle, or an area lamp
SKY_SAMPLES = 64  # cosine-weighted directions per element for the sky
EMITTER_SAMPLES = 64  # shadow rays per point shared out over the emitting faces (emitter_irradiance)
ROUND_SHAPE_SIDES = 48  # disk and ellipse lamps as polygons for the exact factor


@dataclass
class ReceivingPoints:
    """Where direct light is evaluated: points (N, 3) and the unit normals (N, 3) that weigh the
    light arriving there (a texel's shading normal); shadow rays start from the points, lifted off
    the surface along `lift` (N, 3), the surface's own normal."""

    points: np.ndarray
    normals: np.ndarray
    lift: np.ndarray

    @staticmethod
    def at(points: np.ndarray, normals: np.ndarray) -> ReceivingPoints:
        return ReceivingPoints(points, normals, normals)

    def select(self, rows: np.ndarray) -> ReceivingPoints:
        return ReceivingPoints(self.points[rows], self.normals[rows], self.lift[rows])


@dataclass
class EmitterSet:
    """Emitting surfaces as flat polygons: (M, K, 3) corners (the first counts[m] live, the rest
    repeating corner 0), (M,) counts, (M, 3) exitance (W/m^2 per channel), (M, 3) unit normals,
    (M,) areas, (M,) sides (1: only in front of the normal, 2: both sides) and (M,) group: polygons
    of one group (the many faces of an emissive sign, a piece of it each) shoot together,
    `emitter_irradiance`; None: every polygon on its own. flush: points closer than this to an
    emitter's plane lie in it and get none of its light (the ray offset: layers that close are one
    place, a panel laid on a ceiling lights no part of it)."""

    polygons: np.ndarray
    counts: np.ndarray
    exitance: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    sides: np.ndarray
    group: np.ndarray | None = None
    flush: float = 0.0

    def __len__(self) -> int:
        return len(self.counts)

    @staticmethod
    def empty() -> EmitterSet:
        return EmitterSet(np.zeros((0, 4, 3)), np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64))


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


def lamp_irradiance(lamp: Lamp, at: ReceivingPoints, visibility: Visibility | None, seed: int = 0,
                    samples: int = SOFT_SAMPLES) -> np.ndarray:
    """(N, 3) irradiance (W/m^2) the lamp delivers to front-facing points, shadows included, from
    `samples` shadow samples over a lamp with a size (a sphere, a sun's disc, an area)."""
    points, normals = at.points, at.normals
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
            total = total * _visible_fraction_of_sphere(lamp, at, towards, total > 0, visibility, seed, samples)
        else:
            total = total * _visible_share(total > 0, at, visibility, target=lamp.position)
    elif lamp.kind == "sun":
        directions = [-lamp.direction]
        if lamp.radius > 0:
            u, v = tangent_frame(-lamp.direction)
            square = _stratified_square(samples, seed)
            cos_max = np.cos(lamp.radius)
            cos_t = 1.0 - square[:, 0] * (1.0 - cos_max)
            sin_t = np.sqrt(1.0 - cos_t * cos_t)
            phi = 2.0 * np.pi * square[:, 1]
            directions = (cos_t[:, None] * -lamp.direction + sin_t[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
        reach = visibility.diagonal * 4.0 if visibility is not None else 1.0
        for direction in directions:
            value = lamp.power * np.clip(normals @ direction, 0.0, None)
            share = _visible_share(value > 0, at, visibility, offset=direction * reach)
            total += value * share / len(directions)
    elif lamp.kind == "area":
        polygon = area_lamp_polygon(lamp)
        radiance = lamp.power / (np.pi * area_lamp_area(lamp))
        in_front = (points - lamp.position) @ lamp.direction > 0
        exact = np.zeros(count)
        if in_front.any():
            exact[in_front] = np.pi * radiance * point_polygon(points[in_front], normals[in_front], polygon)
        total = exact
        if visibility is not None and in_front.any():
            total = exact * _visible_fraction_of_area(lamp, at, visibility, seed, samples)
    else:
        raise ValueError(f"lamp '{lamp.name}' has unknown kind {lamp.kind!r}")
    return total[:, None] * lamp.colour[None, :]


def _visible_share(lit: np.ndarray, at: ReceivingPoints, visibility: Visibility | None, target: np.ndarray | None = None,
                   offset: np.ndarray | None = None) -> np.ndarray:
    """(N,) 1 where a lit point's shadow ray reaches its source (the point `target`, or the point +
    `offset`: a sun far away), else 0; 1 where not lit."""
    share = np.ones(len(lit))
    index = np.flatnonzero(lit)
    if visibility is None or not len(index):
        return share
    origin = at.points[index]
    end = origin + offset if target is None else np.broadcast_to(target, origin.shape)
    share[index] = visibility.visible(origin, at.lift[index], end, np.zeros((len(index), 3)))
    return share


def _visible_fraction_of_sphere(lamp: Lamp, at: ReceivingPoints, towards: np.ndarray, lit: np.ndarray,
                                visibility: Visibility, seed: int, samples: int) -> np.ndarray:
    """Share of a spherical lamp's disc, seen from each lit point, that the point sees: stratified
    area-uniform samples on the disc through the lamp's centre facing the point."""
    fraction = np.ones(len(at.points))
    index = np.flatnonzero(lit)
    if not len(index):
        return fraction
    axis = towards[index]
    u, v = tangent_frame(axis)
    square = _stratified_square(samples, seed)
    radius = lamp.radius * np.sqrt(square[:, 0])
    angle = 2 * np.pi * square[:, 1]
    seen = np.zeros(len(index))
    inner = at.select(index)
    for r, a in zip(radius, angle):
        sample = lamp.position + r * (np.cos(a) * u + np.sin(a) * v)
        seen += visibility.visible(inner.points, inner.lift, sample, np.zeros((len(index), 3)))
    fraction[index] = seen / len(radius)
    return fraction


def _visible_fraction_of_area(lamp: Lamp, at: ReceivingPoints, visibility: Visibility, seed: int, samples: int) -> np.ndarray:
    """Share of an area lamp's unoccluded contribution that each point sees, from stratified
    samples on the lamp (`visible_fraction_of_polygon`)."""
    u = lamp.axis_u
    v = np.cross(lamp.direction, u)
    round_shape = lamp.shape in ("disk", "ellipse")
    sx, sy = lamp.size if lamp.shape in ("rectangle", "ellipse") else (lamp.size[0], lamp.size[0])
    square = _stratified_square(samples, seed)
    if round_shape:  # concentric-free polar map: area-uniform on the ellipse
        radius = np.sqrt(square[:, 0])
        angle = 2 * np.pi * square[:, 1]
        local = 0.5 * np.stack([radius * np.cos(angle) * sx, radius * np.sin(angle) * sy], axis=1)
    else:
        local = (square - 0.5) * [sx, sy]
    samples = lamp.position + local[:, :1] * u + local[:, 1:] * v
    return visible_fraction_of_polygon(samples, lamp.direction, 1, at, visibility, area_lamp_polygon(lamp))


def visible_fraction_of_polygon(samples: np.ndarray, normal: np.ndarray, sides: int, at: ReceivingPoints,
                                visibility: Visibility, polygon: np.ndarray) -> np.ndarray:
    """(N,) share of a flat Lambertian source's unoccluded light that each point sees: one shadow
    ray to each of the (K, 3) sample points on it, weighted by the kernel cos cos / d^2 there
    (`normal` the source's unit normal, emitting from `sides` sides). Eight samples spread over the
    source go first; a point they all reach (or none of them does) is fully lit (or in umbra), and
    only the others, in a penumbra, take the rest. A point no sample reaches
    (they all lie behind its tangent plane, though part of the source, `polygon`'s live corners,
    is in front of it) casts one ray to the centroid of that part instead."""
    points, normals = at.points, at.normals
    weight_sum = np.zeros(len(points))
    seen_sum = np.zeros(len(points))
    # First a spread-out few samples; only points they do not all agree on (a penumbra) take the rest.
    first = _spread_subset(len(samples))
    unsure = np.ones(len(points), dtype=bool)
    for stage, order in enumerate((first, np.setdiff1d(np.arange(len(samples)), first))):
        rows = np.arange(len(points)) if stage == 0 else np.flatnonzero(unsure)
        if not len(rows):
            break
        seen_any, missed_any = np.zeros(len(rows), dtype=bool), np.zeros(len(rows), dtype=bool)
        for k in order:
            offset = samples[k] - points[rows]
            distance2 = np.maximum(np.einsum("nd,nd->n", offset, offset), 1e-300)
            towards = offset / np.sqrt(distance2)[:, None]
            facing = -(towards @ normal)
            facing = np.abs(facing) if sides == 2 else np.clip(facing, 0.0, None)
            weight = np.clip(np.einsum("nd,nd->n", towards, normals[rows]), 0.0, None) * facing / distance2
            weight_sum[rows] += weight
            lit = np.flatnonzero(weight > 0)
            if len(lit):
                at_lit = rows[lit]
                seen = visibility.visible(at.points[at_lit], at.lift[at_lit],
                                          np.broadcast_to(samples[k], (len(lit), 3)), _source_lift(normal, towards[lit]))
                seen_sum[at_lit] += weight[lit] * seen
                seen_any[lit] |= seen
                missed_any[lit] |= ~seen
        if stage == 0:  # points all of whose first samples agree keep that verdict for the whole source
            unsure = np.zeros(len(points), dtype=bool)
            unsure[rows[seen_any & missed_any]] = True
    fraction = np.where(weight_sum > 0, seen_sum / np.where(weight_sum > 0, weight_sum, 1.0), 1.0)
    blind = np.flatnonzero(weight_sum <= 0)
    if len(blind):
        corners = np.broadcast_to(polygon, (len(blind),) + polygon.shape)
        height = np.einsum("mkd,md->mk", corners - points[blind, None, :], normals[blind])
        front, count = clip_polygons(corners, np.full(len(blind), len(polygon)), height)
        reachable = count >= 3
        if reachable.any():
            target = polygon_centroid_3d(front[reachable])
            rows = blind[reachable]
            fraction[rows] = visibility.visible(at.points[rows], at.lift[rows], target, np.zeros((len(rows), 3)))
    return fraction


def _source_lift(normal: np.ndarray, towards: np.ndarray) -> np.ndarray:
    """(N, 3) the normal a shadow ray's end on a flat source is lifted along: the source's unit
    normal turned to the side of the receivers (`towards`: each receiver's unit direction to the
    source). Both ends of the ray stand off their surfaces alike, so a source flush with a face (a
    panel laid on the ceiling it lights the room from, within a ray offset) is not hidden by it."""
    side = np.where(towards @ normal > 0.0, -1.0, 1.0)
    return side[:, None] * normal[None, :]


def _spread_subset(count: int, size: int = 8) -> np.ndarray:
    """Indices of `size` of `count` stratified samples (in the row-major order of their grid) spread
    over it as a Latin square: one per block of rows, at shifting offsets within it."""
    if count <= size:
        return np.arange(count)
    block = count // size
    return np.arange(size) * block + (np.arange(size) * 3) % block


def polygon_samples(polygon: np.ndarray, count: int, samples: int, seed: int) -> np.ndarray:
    """(samples, 3) stratified area-uniform points on a flat convex polygon (its first `count`
    corners): fan triangles get samples in proportion to their area, each a warped stratified square."""
    fan = np.stack([np.repeat(polygon[:1], count - 2, axis=0), polygon[1 : count - 1], polygon[2:count]], axis=1)
    area = 0.5 * np.linalg.norm(np.cross(fan[:, 1] - fan[:, 0], fan[:, 2] - fan[:, 0]), axis=1)
    if not area.sum() > 0:
        return np.repeat(polygon[:count].mean(axis=0)[None], samples, axis=0)
    quota = area / area.sum() * samples
    share = np.floor(quota).astype(int)
    share[np.argsort(share - quota)[: samples - share.sum()]] += 1
    points = []
    for t, n in enumerate(share):
        if n == 0:
            continue
        square = _stratified_square(int(n), seed + t)
        root = np.sqrt(square[:, :1])
        a, b, c = fan[t]
        points.append((1 - root) * a + root * (1 - square[:, 1:]) * b + root * square[:, 1:] * c)
    return np.concatenate(points)


def emitter_irradiance(emitters: EmitterSet, at: ReceivingPoints, visibility: Visibility | None, seed: int = 0,
                       samples: int = EMITTER_SAMPLES) -> np.ndarray:
    """(N, 3) irradiance the emitting polygons deliver: exitance x Lambert's exact factor from each
    point to each polygon it is in front of (either side for a two-sided emitter), times the share
    of the polygon the point sees, from `samples` shadow rays shared out over the polygons or their
    groups (at least GROUP_SAMPLES a group; one a polygon). A point farther than NEAR_GROUP radii
    from a group takes its light from the group's shadow samples alone (each sample a piece of its
    area: the kernel is smooth there); a nearer one sums Lambert's factor over the group's polygons."""
    total = np.zeros((len(at.points), 3))
    groups = np.arange(len(emitters)) if emitters.group is None else emitters.group
    order = np.argsort(groups, kind="stable")
    bounds = np.flatnonzero(np.diff(groups[order])) + 1
    members = np.split(order, bounds) if len(order) else []
    per_polygon = max(1, samples // max(len(members), 1))
    for k, member in enumerate(members):
        if len(member) == 1:
            total += _polygon_irradiance(emitters, int(member[0]), at, visibility, per_polygon, seed + 7919 * int(member[0]))
        else:
            total += _group_irradiance(emitters, member, at, visibility, max(GROUP_SAMPLES, per_polygon), seed + 104729 * k)
    return total


NEAR_GROUP = 3.0  # radii of a group of emitting polygons within which a point sums their exact factors
GROUP_SAMPLES = 8


def _in_front(emitters: EmitterSet, m: int, points: np.ndarray) -> np.ndarray:
    """Which points polygon m lights: in front of its plane (either side for a two-sided emitter),
    off it (the emitter's own texels and coplanar neighbours, or those flush with it, see none of it)."""
    height = (points - emitters.polygons[m, 0]) @ emitters.normal[m]
    off_plane = max(1e-6 * np.sqrt(emitters.area[m]), emitters.flush)
    return np.abs(height) > off_plane if emitters.sides[m] == 2 else height > off_plane


def _polygon_irradiance(emitters: EmitterSet, m: int, at: ReceivingPoints, visibility: Visibility | None,
                        count: int, seed: int) -> np.ndarray:
    total = np.zeros((len(at.points), 3))
    facing = np.flatnonzero(_in_front(emitters, m, at.points))
    if not len(facing):
        return total
    polygon = emitters.polygons[m]
    live = polygon[: emitters.counts[m]]
    # Lambert's factor is the same from either side of a flat polygon; point_polygon clips it to
    # each point's tangent plane.
    factor = point_polygon(at.points[facing], at.normals[facing], live)
    lit = facing[factor > 0]
    factor = factor[factor > 0]
    if not len(lit):
        return total
    if visibility is not None:
        spots = polygon_samples(polygon, int(emitters.counts[m]), count, seed)
        factor = factor * visible_fraction_of_polygon(spots, emitters.normal[m], int(emitters.sides[m]), at.select(lit), visibility, live)
    total[lit] = factor[:, None] * emitters.exitance[m][None, :]
    return total


def _group_irradiance(emitters: EmitterSet, member: np.ndarray, at: ReceivingPoints, visibility: Visibility | None,
                      count: int, seed: int) -> np.ndarray:
    """A group's light: stratified samples over its polygons by area, each standing for an equal
    share of the group's area; far points sum the samples' kernels times their visibility, near
    ones Lambert's exact factors over the polygons times the samples' visible share."""
    points, normals = at.points, at.normals
    area = emitters.area[member]
    centre = (area[:, None] * emitters.polygons[member, 0]).sum(axis=0) / area.sum()
    radius = float(np.linalg.norm(emitters.polygons[member] - centre, axis=2).max())
    cumulative = np.cumsum(area) / area.sum()
    square = _stratified_square(count, seed)
    pick = np.minimum(np.searchsorted(cumulative, (np.arange(count) + 0.5) / count), len(member) - 1)
    which = member[pick]
    # a point in each picked polygon's fan triangle (0, 1, 2) or (0, 2, 3), area-uniform
    corners = emitters.polygons[which]
    second = (emitters.counts[which] == 4) & (square[:, 0] > 0.5)
    u = np.where(emitters.counts[which] == 4, np.mod(2 * square[:, 0], 1.0), square[:, 0])
    root = np.sqrt(u)[:, None]
    b = np.where(second[:, None], corners[:, 2], corners[:, 1])
    c = np.where(second[:, None], corners[:, 3], corners[:, 2])
    spots = (1 - root) * corners[:, 0] + root * (1 - square[:, 1:]) * b + root * square[:, 1:] * c
    piece = area.sum() / count
    distance = np.linalg.norm(points - centre, axis=1)
    near = distance < NEAR_GROUP * radius
    total = np.zeros((len(points), 3))
    # Far points: the samples' kernels, each one ray.
    far = np.flatnonzero(~near)
    if len(far):
        for k in range(count):
            m = int(which[k])
            offset = spots[k] - points[far]
            d2 = np.maximum(np.einsum("nd,nd->n", offset, offset), 1e-300)
            towards = offset / np.sqrt(d2)[:, None]
            facing = -(towards @ emitters.normal[m])
            facing = np.abs(facing) if emitters.sides[m] == 2 else np.clip(facing, 0.0, None)
            kernel = np.clip(np.einsum("nd,nd->n", towards, normals[far]), 0.0, None) * facing / (np.pi * d2) * piece
            lit = np.flatnonzero(kernel > 0)
            if not len(lit):
                continue
            if visibility is not None:
                rows = far[lit]
                seen = visibility.visible(at.points[rows], at.lift[rows],
                                          np.broadcast_to(spots[k], (len(lit), 3)), _source_lift(emitters.normal[m], towards[lit]))
                kernel[lit] *= seen
            total[far] += kernel[:, None] * emitters.exitance[m][None, :]
    # Near points: exact factors over every polygon of the group, times the visible share.
    close = np.flatnonzero(near)
    if len(close):
        exact = np.zeros((len(close), 3))
        for m in member:
            facing = np.flatnonzero(_in_front(emitters, int(m), points[close]))
            if len(facing):
                factor = point_polygon(points[close][facing], normals[close][facing], emitters.polygons[m][: emitters.counts[m]])
                exact[facing] += factor[:, None] * emitters.exitance[m][None, :]
        lit = np.flatnonzero(exact.max(axis=1) > 0)
        if len(lit) and visibility is not None:
            # the group as one source for the shadow estimate: its mean normal, both sides if any polygon emits both ways
            vector = (area[:, None] * emitters.normal[member]).sum(axis=0)
            normal = vector / max(np.linalg.norm(vector), 1e-300)
            sides = 2 if (emitters.sides[member] == 2).any() or np.linalg.norm(vector) < 0.5 * area.sum() else 1
            largest = int(member[np.argmax(area)])
            share = visible_fraction_of_polygon(spots, normal, sides, at.select(close[lit]), visibility,
                                                emitters.polygons[largest][: emitters.counts[largest]])
            exact[lit] *= share[:, None]
        total[close] += exact
    return total


def sky_irradiance(sky: np.ndarray, at: ReceivingPoints, visibility: Visibility | None, seed: int = 0) -> np.ndarray:
    """(N, 3) irradiance from a uniform sky of radiance `sky` at infinity: pi L times the
    cosine-weighted share of directions that escape the scene (stratified, the same for every
    point up to its own frame; direction k leaves from origin k mod S)."""
    points, normals = at.points, at.normals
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
        # A direction below the surface itself (a shading normal tilted off it) is blocked by it.
        above = np.einsum("nd,nd->n", direction, at.lift) > 0
        escaped += above & visibility.visible(at.points, at.lift, at.points + reach * direction, np.zeros_like(points))
    return np.pi * (escaped / len(local))[:, None] * sky[None, :]
