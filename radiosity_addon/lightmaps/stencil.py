"""Fixed weights that carry the solve's values to the texels, so the texels follow the solve at the
cost of a sparse product (interpolation, gathering rays, smoothing, the hot elements' rays)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Stencil:
    """Weights from elements to receivers: entry k gives receiver rows[k] weights[k] times element
    cols[k]'s value (an interpolation's weights sum to 1 for each receiver that has any)."""

    rows: np.ndarray
    cols: np.ndarray
    weights: np.ndarray
    receivers: int

    def apply(self, values: np.ndarray) -> np.ndarray:
        """(receivers, C) the weighted sums of `values` (elements, C), each channel by one bincount
        (which adds in the entries' order, as np.add.at does, many times faster)."""
        flat = values.reshape(len(values), -1)
        return np.stack([np.bincount(self.rows, weights=self.weights * np.take(np.ascontiguousarray(flat[:, c]), self.cols),
                                     minlength=self.receivers) for c in range(flat.shape[1])],
                        axis=1).reshape((self.receivers,) + values.shape[1:])
