"""Point-to-point visibility with Embree (embreex) over the scene's triangles.

Embree works in float32 and has tnear fixed at 0, so the scene is recentred on its bounding box and
divided by its diagonal, and every ray starts and stops a small distance off the surfaces. That
distance is relative to the scene's size, never an absolute epsilon, and because Embree sees the same
unit-sized float32 numbers whatever the scene's units, a scene scaled or moved gets the same answers,
down to rays that graze an edge.
"""
from __future__ import annotations

import numpy as np

# Offset of ray ends along their surface normals, as a fraction of the scene's bounding-box diagonal.
# float32 resolves about 6e-8 of the (recentred) coordinates, so this is ~1000x above round-off and
# far below any texel spacing a bake would use.
RAY_OFFSET = 1e-5


class Visibility:
    """Occlusion queries between surface points; triangles occlude from both sides."""

    def __init__(self, triangles: np.ndarray, scene_diagonal: float | None = None) -> None:
        """triangles: (T, 3, 3) occluders. scene_diagonal: size of the whole scene, which sets the
        ray offset (default: the occluders' own bounding-box diagonal); a scene traced with a subset
        of its triangles as occluders must pass it so the offset, and so the answer, stays the same."""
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
        self.rays_cast = 0
        self.rays_skipped = 0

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
        float32, as Embree takes it; segments no longer than two offsets are unblocked. Rays that
        miss the occluders are not filtered here: Embree rejects them at its root box several
        times faster than a numpy slab test (measured 25 vs 85-115 ns a ray).
        """
        direction = end - start
        length = np.sqrt(np.einsum("nd,nd->n", direction, direction))
        result = np.ones(len(end), dtype=bool)
        cast = length > np.float32(2.0 * self.offset)
        every = bool(cast.all())  # the usual case: no compaction copies
        if not every:
            cast = np.flatnonzero(cast)
            direction, start, length = direction[cast], start[cast], length[cast]
        count = len(length)
        self.rays_skipped += len(end) - count
        if not count:
            return result
        trim = np.float32(self.offset) / length
        origins = start + trim[:, None] * direction
        dists = np.float32(1.0) - np.float32(2.0) * trim
        unblocked = np.asarray(self._scene.run(origins, direction, query="OCCLUDED", dists=dists)) < 0
        self.rays_cast += count
        if every:
            return unblocked
        result[cast] = unblocked
        return result
