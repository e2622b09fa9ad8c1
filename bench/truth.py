"""Ground truth and error metrics for the accuracy study (bench-side, independent of the engine's
form-factor code).

Texel truth is the texel *average* (the texel's footprint integrated with a 4 x 4 Gauss-Legendre
rule), because that is what a texel of a lightmap stands for and what Cycles' jittered bake samples.
"""
from __future__ import annotations

import numpy as np

# 4-point Gauss-Legendre on [0, 1]
_GL_X = 0.5 + 0.5 * np.array([-0.8611363115940526, -0.3399810435848563, 0.3399810435848563, 0.8611363115940526])
_GL_W = 0.5 * np.array([0.3478548451374538, 0.6521451548625461, 0.6521451548625461, 0.3478548451374538])
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def lambert_polygon(points: np.ndarray, normals: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Lambert's exact form factor from differential areas (points (M,3), unit normals (M,3)) to one
    convex polygon (K,3) lying wholly in front of every point's tangent plane (no clipping)."""
    a = polygon[None, :, :] - points[:, None, :]  # (M, K, 3)
    b = np.roll(a, -1, axis=1)
    cross = np.cross(a, b)
    length = np.linalg.norm(cross, axis=2)
    theta = np.arctan2(length, np.einsum("mkd,mkd->mk", a, b))
    gamma_n = np.einsum("mkd,md->mk", cross, normals) / np.where(length > 0, length, 1.0)
    return np.abs((theta * gamma_n).sum(axis=1)) / (2.0 * np.pi)


def texel_average(footprint_quads: np.ndarray, normals: np.ndarray, function) -> np.ndarray:
    """Average of function(points, normals) -> (M,) over each bilinear quad footprint (N, 4, 3)."""
    u, v = np.meshgrid(_GL_X, _GL_X, indexing="ij")
    w = np.outer(_GL_W, _GL_W).ravel()
    u, v = u.ravel(), v.ravel()
    c = footprint_quads
    points = (
        ((1 - u) * (1 - v))[None, :, None] * c[:, None, 0]
        + (u * (1 - v))[None, :, None] * c[:, None, 1]
        + (u * v)[None, :, None] * c[:, None, 2]
        + ((1 - u) * v)[None, :, None] * c[:, None, 3]
    )  # (N, 16, 3)
    n = len(c)
    values = function(points.reshape(-1, 3), np.repeat(normals, len(w), axis=0)).reshape(n, len(w))
    return values @ w


def metrics(ours: np.ndarray, truth: np.ndarray, area: np.ndarray, floor: float | None = None) -> dict:
    """Error of (N, 3) radiance against (N, 3) truth over N texels of the given areas.

    rmse:          root mean square over texels and channels (radiance units).
    rel_rmse:      rmse / mean truth radiance (so scenes of any brightness compare).
    p95_rel:       95th percentile over texels of |ours - truth| / |truth| (RGB norms); texels whose
                   truth is below 1% of the mean (full shadow) are left out of this one.
    mean_rel:      |area-weighted mean of ours - that of truth| / that of truth (luminance).
    floor (optional): the reference's own RMS noise at these texels; rel_rmse_floor = floor / mean.
    """
    diff = ours - truth
    rmse = float(np.sqrt(np.mean(diff**2)))
    mean_truth = float(np.mean(truth))
    norm_truth = np.linalg.norm(truth, axis=1)
    lit = norm_truth > 0.01 * float(norm_truth.mean())
    rel = np.linalg.norm(diff[lit], axis=1) / norm_truth[lit]
    lum_ours = float(area @ (ours @ LUMINANCE))
    lum_truth = float(area @ (truth @ LUMINANCE))
    out = {
        "texels": int(len(truth)),
        "rmse": rmse,
        "rel_rmse": rmse / mean_truth,
        "p95_rel": float(np.percentile(rel, 95)) if len(rel) else float("nan"),
        "mean_rel": abs(lum_ours - lum_truth) / lum_truth,
    }
    if floor is not None:
        out["floor_rmse"] = floor
        out["rel_floor"] = floor / mean_truth
        out["rel_rmse_above_floor"] = float(np.sqrt(max(rmse**2 - floor**2, 0.0))) / mean_truth
    return out


def pair_noise(a: np.ndarray, b: np.ndarray) -> float:
    """RMS noise of one of two independent, equally noisy unbiased estimates a, b of the same values
    (over all entries): E[(a - b)^2] = 2 sigma^2. Their mean has noise pair_noise / sqrt(2)."""
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2) / 2.0))
