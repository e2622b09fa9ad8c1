"""Element footprints as the form factors integrate over them: the near and mid-field quadrature
points, each footprint's open part (outside closed objects), and what makes a pair's evaluation
independent of the elements' order (their rank by position, the lifted ray ends).

Computed once per bake, before any factor, by `ShotKernel`; the kernel reads them for every pair.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..elements.sampling import ElementSet
from ..geometry import polygon_area_3d
from ..settings import BakeCancelled
from ..transport.form_factors import MID_ORDER, NEAR_ORDER, footprint_quadrature
from ..transport.visibility import Visibility

# Footprint points probed per call of Visibility.enclosed (5 rays each; about 0.1 s, so a cancel
# waits no longer than that).
PROBES_PER_CALL = 1 << 15


@dataclass
class Footprints:
    """Each element's footprint: its area, quadrature points and weights, open share, live corners,
    rank and lifted ray end. `elements` are the elements given, moved and shrunk to the open parts
    of footprints partly inside closed objects (`_leave_out_enclosed_parts`)."""

    elements: ElementSet
    visibility: Visibility | None
    patch_ids: np.ndarray | None = None  # (N,) each element's patch in the numbering of Visibility's triangle_patch
    should_cancel: Callable[[], bool] | None = None  # polled while footprints are probed
    # (N,) which elements' footprints are the surface itself (texels), so may be probed for parts inside
    # closed objects; None: all. Merged elements' square footprints only stand in for their area.
    probed: np.ndarray | None = None
    area: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.area = polygon_area_3d(self.elements.footprint)
        fp = self.area
        # An element's area is its share of the shooting (smaller on coincident layers,
        # coincident.share_coincident), its footprint its size: factors from a footprint scale by this.
        self.shooting_scale = np.where(fp > 0, self.elements.area / np.where(fp > 0, fp, 1.0), 1.0)
        self.near_points, self.near_weights = footprint_quadrature(self.elements.footprint, NEAR_ORDER)
        self.mid_points, self.mid_weights = footprint_quadrature(self.elements.footprint, MID_ORDER)
        self.open_share = np.ones(len(fp))
        if self.visibility is not None:
            self._leave_out_enclosed_parts()
        # Live corners of each footprint (the rest repeat corner 0): Lambert's sum skips the padding.
        footprint = self.elements.footprint
        padding = np.all(footprint == footprint[:, :1], axis=2)
        padding[:, :3] = False
        live = ~padding
        self.corner_count = np.where(live.all(axis=1), footprint.shape[1], np.argmax(~live, axis=1))
        # A pair is evaluated the same way whichever of its elements comes first in the arrays, so the
        # answer depends neither on their order nor on the scene's scale or position: the visibility
        # ray starts at the element of lower rank (by position), and footprints of equal area (to
        # rounding) are integrated over that one.
        p = self.elements.position
        self.ray_ends = self.visibility.lift(p, self.elements.normal) if self.visibility is not None else None
        self.rank = np.empty(len(fp), dtype=np.int64)
        self.rank[np.lexsort((p[:, 2], p[:, 1], p[:, 0]))] = np.arange(len(fp))

    def _leave_out_enclosed_parts(self) -> None:
        """Footprints partly inside a closed object (a floor texel half under a block) keep only
        their open part: quadrature points inside (`Visibility.enclosed`) get no weight, the open
        share (by the near quadrature) scales the element's area and footprint area, and the element moves to
        the open part's centroid, off the contact line. B is then the open part's radiosity; a texel
        holds the mean over its area, open_share x B (the buried part is black), as Cycles bakes it.
        Footprints wholly inside keep their position and get no area: they shoot nothing."""
        v = self.elements
        near_in = self._inside(self.near_points)
        if self.probed is not None:
            near_in &= self.probed[:, None]
        if not near_in.any():
            return
        mid_in = self._inside(self.mid_points)
        if self.probed is not None:
            mid_in &= self.probed[:, None]
        open_near = np.where(near_in, 0.0, self.near_weights)
        share = np.where(near_in.any(axis=1), open_near.sum(axis=1), 1.0)
        touched = np.flatnonzero(near_in.any(axis=1))
        partial = touched[share[touched] > 0.0]
        position = v.position.copy()
        position[partial] = np.einsum("np,npd->nd", open_near[partial], self.near_points[partial]) / share[partial, None]
        self.near_weights = _renormalised(open_near, touched)
        self.mid_weights = _renormalised(np.where(mid_in, 0.0, self.mid_weights), touched)
        fields = {name: getattr(v, name) for name in ElementSet.__dataclass_fields__}
        fields.update(position=position, area=v.area * share)
        self.elements = ElementSet(**fields)
        self.area = self.area * share
        self.open_share = share

    def area_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, P, 3) points and (N, P) weights averaging a function over each element's open footprint
        (the mid-field Gauss points); an element whose footprint only stands in for its area (a merged
        element) gets its own position, weight 1."""
        points, weights = self.mid_points.copy(), self.mid_weights.copy()
        if self.probed is not None:
            stand_in = ~self.probed
            points[stand_in] = self.elements.position[stand_in, None, :]
            weights[stand_in] = 0.0
            weights[stand_in, 0] = 1.0
        return points, weights

    def _inside(self, points: np.ndarray) -> np.ndarray:
        """(N, P) which quadrature points of each footprint lie inside a closed object, probed in
        chunks of PROBES_PER_CALL points with a cancel check between them."""
        count = points.shape[1]
        rows = np.arange(len(self.elements)) if self.probed is None else np.flatnonzero(self.probed)
        flat = points[rows].reshape(-1, 3)
        normals = np.repeat(self.elements.normal[rows], count, axis=0)
        patches = None if self.patch_ids is None else np.repeat(self.patch_ids[rows], count)
        inside = np.empty(len(flat), dtype=bool)
        for s in range(0, len(flat), PROBES_PER_CALL):
            if self.should_cancel is not None and self.should_cancel():
                raise BakeCancelled("bake cancelled")
            part = slice(s, s + PROBES_PER_CALL)
            inside[part] = self.visibility.enclosed(flat[part], normals[part], None if patches is None else patches[part])
        result = np.zeros((len(self.elements), count), dtype=bool)
        result[rows] = inside.reshape(len(rows), count)
        return result


def _renormalised(weights: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Quadrature weights whose given rows are scaled to sum to 1 again (all-zero rows stay zero)."""
    out = weights.copy()
    total = out[rows].sum(axis=1, keepdims=True)
    out[rows] = np.where(total > 0, out[rows] / np.where(total > 0, total, 1.0), 0.0)
    return out
