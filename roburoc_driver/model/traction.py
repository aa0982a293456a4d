"""Traction ellipses of the force transmission matrix D (shared/DESIGN.md, capability 1): the index
sigma = det(D_f^T D_f)^(1/2) and its normal-force-weighted variant."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TractionEllipse:
    """Traction ellipse(-oid) of the force part ``D_f`` (rows = wheels) of ``D``.

    Unweighted: ``{D_f^T u : |u| <= 1}``, semi-axes = singular values of ``D_f``,
    ``sigma = det(D_f^T D_f)^(1/2)`` (their product).  Weighted by the normal-force
    distribution ``P = diag(f_N,i / mean_j f_N,j)`` (a wheel carrying no load transmits no
    traction; equal loads give ``P = I``): ``{D_f^T P u}``, semi-axes = square roots of the
    eigenvalues of ``D_f^T P P^T D_f`` (whose singular values are their squares),
    ``sigma_weighted = det(D_f^T P P^T D_f)^(1/2)``.  ``axes`` columns are the semi-axis vectors.
    """

    sigma: float
    sigma_weighted: float
    singular_values: np.ndarray
    weighted_singular_values: np.ndarray
    axes: np.ndarray
    weighted_axes: np.ndarray


def traction_ellipse(D_f: np.ndarray, f_n: np.ndarray) -> TractionEllipse:
    """Traction ellipse of ``D_f`` (one row per wheel) with normal forces ``f_n`` per wheel."""
    f_n = np.asarray(f_n, dtype=float)
    mean = float(np.mean(f_n))
    P = np.diag(np.clip(f_n, 0.0, None) / mean) if mean > 0 else np.zeros((len(f_n),) * 2)

    def ellipse(M: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        vals, vecs = np.linalg.eigh(M.T @ M)
        vals = np.clip(vals[::-1], 0.0, None)
        sv = np.sqrt(vals)
        return float(np.sqrt(np.prod(vals))), sv, vecs[:, ::-1] * sv

    s, sv, ax = ellipse(D_f)
    sw, svw, axw = ellipse(P.T @ D_f)
    return TractionEllipse(s, sw, sv, svw, ax, axw)
