"""Point-to-point visibility with Embree (embreex) over the scene's triangles.

Embree works in float32 and has tnear fixed at 0, so the scene is recentred on its bounding box and
divided by its diagonal, and every ray starts and stops a small distance off the surfaces. That
distance is relative to the scene's size, never an absolute epsilon, and because Embree sees the same
unit-sized float32 numbers whatever the scene's units, a scene scaled or moved gets the same answers,
down to rays that graze an edge.
"""
from __future__ import annotations

import threading

import numpy as np

from ..geometry import tangent_frame

# Offset of ray ends along their surface normals, as a fraction of the scene's bounding-box diagonal.
# float32 resolves about 6e-8 of the (recentred) coordinates, so this is ~1000x above round-off and
# far below any texel spacing a bake would use.
RAY_OFFSET = 1e-5


class Visibility:
    """Occlusion queries between surface points; triangles occlude from both sides."""

    def __init__(self, triangles: np.ndarray, scene_diagonal: float | None = None, triangle_patch: np.ndarray | None = None) -> None:
        """triangles: (T, 3, 3) occluders. scene_diagonal: size of the whole scene, which sets the
        ray offset (default: the occluders' own bounding-box diagonal); a scene traced with a subset
        of its triangles as occluders must pass it so the offset, and so the answer, stays the same.
        triangle_patch: (T,) the patch each triangle belongs to, for `enclosed`."""
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        triangles = np.asarray(triangles, dtype=np.float64)
        flat = triangles.reshape(-1, 3)
        low, high = flat.min(axis=0), flat.max(axis=0)
        self.centre = 0.5 * (low + high)
        self.diagonal = scene_diagonal or float(np.linalg.norm(high - low)) or 1.0
        self._unit = 1.0 / self.diagonal  # Embree's coordinates: (x - centre) / diagonal
        self.offset = RAY_OFFSET  # in those coordinates
        self._scene = rtcore_scene.EmbreeScene()
        self._mesh = TriangleMesh(self._scene, ((triangles - self.centre) * self._unit).astype(np.float32))
        # Front side of each triangle by its winding, as the surfaces' normals are (for `enclosed`).
        self._triangle_normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        self._triangle_patch = None if triangle_patch is None else np.asarray(triangle_patch)
        self.rays_cast = 0
        self.rays_skipped = 0
        self._counting = threading.Lock()  # threads trace at once (texel chunks, matrix blocks): counts add exactly

    def _count(self, cast: int, skipped: int = 0) -> None:
        with self._counting:
            self.rays_cast += cast
            self.rays_skipped += skipped

    def enclosed(self, points: np.ndarray, normals: np.ndarray, patches: np.ndarray | None = None) -> np.ndarray:
        """(M,) True where a surface point lies inside a closed object, such as a floor point under
        a block: every probe ray from it (along its normal, and 60 degrees off it towards four
        tangent directions) first meets the back of a triangle. A point outside every object sees a
        front face or nothing along some probe. (Lightmappers call such texels invalid by their
        back-face hits; here all probes must agree, so a point under a hovering one-sided card,
        which some probe passes, stays open.) patches: (M,) each point's own patch, in the
        numbering of `triangle_patch`; a probe passes through its own patch, which a point of a
        non-planar quad's flat footprint may lie just behind."""
        points = np.asarray(points, dtype=np.float64)
        normals = np.asarray(normals, dtype=np.float64)
        inside = np.ones(len(points), dtype=bool)
        if not len(points):
            return inside
        u, v = tangent_frame(normals)
        sin60, cos60 = np.sin(np.pi / 3), np.cos(np.pi / 3)
        probes = [normals] + [cos60 * normals + sin60 * sign * t for t in (u, v) for sign in (1.0, -1.0)]
        start = self.lift(points, normals)
        own_patch = patches is not None and self._triangle_patch is not None
        for direction in probes:
            direction = direction.astype(np.float32)
            origin = start.copy()
            reach = np.full(len(points), 2.0, dtype=np.float32)  # past the unit-sized scene
            back = np.zeros(len(points), dtype=bool)
            todo = np.arange(len(points))
            for _ in range(4):  # at most a few crossings of the point's own patch
                hit = self._scene.run(origin[todo], direction[todo], query="INTERSECT", output=True, dists=reach[todo].copy())
                self._count(len(todo))
                prim = np.asarray(hit["primID"])
                found = prim >= 0
                again = np.zeros(len(todo), dtype=bool)
                if own_patch:
                    again[found] = self._triangle_patch[prim[found]] == patches[todo[found]]
                final = found & ~again
                back[todo[final]] = np.einsum("nd,nd->n", direction[todo[final]], self._triangle_normal[prim[final]]) > 0.0
                if not again.any():
                    break
                step = np.asarray(hit["tfar"])[again] + np.float32(self.offset)
                todo = todo[again]
                origin[todo] += step[:, None] * direction[todo]
                reach[todo] -= step
            inside &= back
        return inside

    def warm(self) -> None:
        """Build the ray structure now (Embree builds it on a scene's first query), with one ray that
        counts for nothing: work timed after this is the rays' own."""
        self._scene.run(np.zeros((1, 3), dtype=np.float32), np.array([[0.0, 0.0, 1.0]], dtype=np.float32))

    def first_hits(self, points: np.ndarray, lift: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M,) the triangle each ray from a surface point (lifted along `lift`) along its unit
        direction meets first (-1: none), whether it meets that triangle's front side (its
        winding's), and how far from the point (scene units)."""
        start = self.lift(points, lift)
        direction = np.asarray(directions, dtype=np.float32)
        reach = np.full(len(start), 2.0, dtype=np.float32)  # past the unit-sized scene
        hit = self._scene.run(start, direction, query="INTERSECT", output=True, dists=reach)
        self._count(len(start))
        prim = np.asarray(hit["primID"]).astype(np.int64)
        front = np.zeros(len(prim), dtype=bool)
        found = prim >= 0
        front[found] = np.einsum("nd,nd->n", direction[found], self._triangle_normal[prim[found]]) < 0.0
        distance = np.asarray(hit["tfar"], dtype=np.float64) * self.diagonal + self.offset * self.diagonal
        return prim, front, distance

    def side_normals(self, prim: np.ndarray, front: np.ndarray) -> np.ndarray:
        """(M, 3) unit normals of the sides that `first_hits` met: each triangle's winding normal where
        it met the front, the reverse where it met the back."""
        normal = self._triangle_normal[prim]
        normal = normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
        return np.where(np.asarray(front, dtype=bool)[:, None], normal, -normal)

    def escapes(self, points: np.ndarray, lift: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(M,) True where a ray from a surface point (lifted along `lift`) along its direction meets
        nothing: `first_hits`' misses, by Embree's occlusion query, which stops at any hit."""
        start = self.lift(points, lift)
        reach = np.full(len(start), 2.0, dtype=np.float32)  # past the unit-sized scene
        self._count(len(start))
        return np.asarray(self._scene.run(start, np.asarray(directions, dtype=np.float32), query="OCCLUDED", dists=reach)) < 0

    def lift(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """(M, 3) float32 ray ends in Embree's coordinates: each point lifted off its surface by the
        offset along its normal (zero normals: not lifted). Precompute once for points queried often."""
        return ((points - self.centre) * self._unit + self.offset * normals).astype(np.float32)

    def visible(self, origin: np.ndarray, origin_normal: np.ndarray, targets: np.ndarray, target_normals: np.ndarray) -> np.ndarray:
        """(M,) True where the segment from origin (3,) or origins (M, 3) to each target (M, 3) is
        unblocked; both ends lifted off their surfaces along their normals (`lift`)."""
        start = self.lift(np.broadcast_to(origin, np.shape(targets)), np.broadcast_to(origin_normal, np.shape(targets)))
        return self.visible_lifted(start, self.lift(targets, target_normals))

    def visible_lifted(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """(M,) True where the segment between lifted ends (`lift`) is unblocked.

        Front sides face each other for every pair the solver asks about, and the ray covers the
        segment less one offset at each end. The trim is the same at both ends so the answer does
        not depend on which end the ray starts from: the factor matrix casts one ray per pair and
        uses it both ways. (A point on a contact line, a floor texel centre at the foot of a wall,
        would otherwise see the wall it touches at distance zero from its own end only.) All in
        float32, as Embree takes it. Rays that miss the occluders are not filtered here: Embree
        rejects them at its root box several times faster than a numpy slab test (measured 25 vs
        85-115 ns a ray).

        A segment no longer than two offsets joins points at the same spot on two layers (the two
        sides of a zero-thickness wall, a face laid on another): trimmed, it would be empty and
        always unblocked, and the two sides of a back-to-back wall would see each other. It is
        cast whole instead, so a layer lying between the two lifted ends blocks it, as it blocks
        every other ray reaching that side; zero-length segments (coincident ends) are unblocked.
        """
        direction = end - start
        length = np.sqrt(np.einsum("nd,nd->n", direction, direction))
        result = np.ones(len(end), dtype=bool)
        cast = length > 0
        every = bool(cast.all())  # the usual case: no compaction copies
        if not every:
            cast = np.flatnonzero(cast)
            direction, start, length = direction[cast], start[cast], length[cast]
        count = len(length)
        self._count(0, len(end) - count)
        if not count:
            return result
        trim = np.where(length > np.float32(2.0 * self.offset), np.float32(self.offset) / length, np.float32(0.0))
        origins = start + trim[:, None] * direction
        dists = np.float32(1.0) - np.float32(2.0) * trim
        unblocked = np.asarray(self._scene.run(origins, direction, query="OCCLUDED", dists=dists)) < 0
        self._count(count)
        if every:
            return unblocked
        result[cast] = unblocked
        return result
