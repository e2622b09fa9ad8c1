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
        # Box around the occluders, slightly grown: a segment that misses it cannot be blocked.
        self._box_low = (low - self.centre) * self._unit - self.offset
        self._box_high = (high - self.centre) * self._unit + self.offset
        self.rays_cast = 0
        self.rays_skipped = 0

    def visible(self, origin: np.ndarray, origin_normal: np.ndarray, targets: np.ndarray, target_normals: np.ndarray) -> np.ndarray:
        """(M,) True where the segment from origin (3,) to each target (M, 3) is unblocked.

        Both ends are lifted off their surfaces along their normals (front sides face each other
        for every pair the solver asks about), and the ray covers the segment between them less one
        offset at each end. The trim is the same at both ends so the answer does not depend on which
        end the ray starts from: the factor matrix casts one ray per pair and uses it both ways. (A
        point on a contact line, a floor texel centre at the foot of a wall, would otherwise see
        the wall it touches at distance zero from its own end only.)
        """
        start = (origin - self.centre) * self._unit + self.offset * origin_normal
        end = (targets - self.centre) * self._unit + self.offset * target_normals
        direction = end - start
        length = np.linalg.norm(direction, axis=1)
        result = np.ones(len(targets), dtype=bool)
        cast = (length > 2.0 * self.offset) & self._meets_box(start, direction)
        self.rays_skipped += int(len(targets) - cast.sum())
        if not cast.any():
            return result
        direction = direction[cast]
        trim = self.offset / length[cast]
        origins = (np.broadcast_to(start, end.shape)[cast] + trim[:, None] * direction).astype(np.float32)
        dists = (1.0 - 2.0 * trim).astype(np.float32)
        hits = self._scene.run(origins, direction.astype(np.float32), query="OCCLUDED", dists=dists)
        self.rays_cast += int(cast.sum())
        result[cast] = np.asarray(hits) < 0
        return result

    def _meets_box(self, start: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """(M,) whether each segment start + t direction, t in [0, 1], meets the occluders' box
        (slab test); segments that miss it skip their ray."""
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse = 1.0 / direction
            t_low = (self._box_low - start) * inverse
            t_high = (self._box_high - start) * inverse
        t_near = np.nanmax(np.minimum(t_low, t_high), axis=1)
        t_far = np.nanmin(np.maximum(t_low, t_high), axis=1)
        # A zero direction component gives nan (start on a slab plane) or +-inf: nan drops out of
        # the max/min; +-inf correctly says whether the start lies within that slab.
        return (np.maximum(t_near, 0.0) <= np.minimum(t_far, 1.0))
