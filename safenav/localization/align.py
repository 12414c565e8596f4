r"""Umeyama alignment (least-squares similarity transform between point sets).

Given estimate points :math:`x_i` and reference points :math:`y_i` (m), find
rotation :math:`R`, translation :math:`t` (m) and scale :math:`c` minimising
:math:`\sum_i \|y_i - (c R x_i + t)\|^2` (Umeyama, IEEE PAMI 1991):

.. math::

    \Sigma = \tfrac1n \sum (y_i-\bar y)(x_i-\bar x)^\top = U D V^\top,\quad
    R = U S V^\top,\quad S = \mathrm{diag}(1,…,1,\det U \det V),

    c = \mathrm{tr}(DS)/\sigma_x^2,\quad t = \bar y - c R \bar x.

SE(2) uses the x, y coordinates only (a rotation about z); SE(3) all three.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from safenav.errors import TrajectoryError

FloatArray = NDArray[np.float64]
AlignMode = Literal["se2", "se3", "none"]


@dataclass(frozen=True)
class Alignment:
    """``y ≈ scale · rotation @ x + translation_m`` in ``dim`` dimensions."""

    mode: AlignMode
    with_scale: bool
    rotation: FloatArray
    translation_m: FloatArray
    scale: float

    def apply(self, xyz_m: FloatArray) -> FloatArray:
        """Transform ``(N, 3)`` estimate positions into the reference frame.

        SE(2) leaves ``z`` untouched (the planar error ignores it).
        """
        out = np.array(xyz_m, dtype=np.float64, copy=True)
        d = self.rotation.shape[0]
        out[:, :d] = self.scale * out[:, :d] @ self.rotation.T + self.translation_m
        return out

    def describe(self) -> str:
        """One line: the mode, rotation angle (deg), translation (m) and scale."""
        if self.mode == "none" and not self.with_scale:
            return "no alignment"
        name = {"se2": "SE(2)", "se3": "SE(3)", "none": "scale only"}[self.mode]
        if self.with_scale and self.mode != "none":
            name = name.replace("SE", "Sim")
        t = ", ".join(f"{v:.4f}" for v in self.translation_m)
        return (
            f"{name} Umeyama: rotation {self.rotation_deg:.3f} deg, translation ({t}) m,"
            f" scale {self.scale:.6f}"
        )

    @property
    def rotation_deg(self) -> float:
        """The rotation's angle (about its axis), deg."""
        c = (np.trace(self.rotation) - (self.rotation.shape[0] - 2)) / 2.0
        return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def umeyama(
    x: FloatArray, y: FloatArray, with_scale: bool = False
) -> tuple[FloatArray, FloatArray, float]:
    """``(R, t, c)`` minimising ``Σ‖y_i − (c R x_i + t)‖²``; ``x``, ``y`` are ``(N, d)``."""
    if x.shape != y.shape or x.ndim != 2:
        raise TrajectoryError(f"alignment needs two (N, d) point sets, got {x.shape}, {y.shape}")
    n, m = x.shape
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    var_x = float(np.sum(xc * xc)) / n
    cov = yc.T @ xc / n
    u, d, vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(np.float64).eps) < m - 1:
        raise TrajectoryError(
            "alignment is degenerate: the associated positions are (nearly) all on one "
            "point or line; align with --align none or record more motion"
        )
    s = np.eye(m)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s[m - 1, m - 1] = -1.0
    r = u @ s @ vt
    c = float(np.trace(np.diag(d) @ s)) / var_x if with_scale else 1.0
    t = my - c * (r @ mx)
    return r, t, c


def align(
    est_xyz_m: FloatArray, ref_xyz_m: FloatArray, mode: AlignMode, with_scale: bool = False
) -> Alignment:
    """The alignment taking associated estimate positions onto the reference ones.

    ``mode="none"`` with ``with_scale`` corrects the scale only (evo's
    ``--correct_scale`` without ``--align``).
    """
    if mode == "se2":
        r, t, c = umeyama(est_xyz_m[:, :2], ref_xyz_m[:, :2], with_scale)
        return Alignment(mode, with_scale, r, t, c)
    if mode == "se3":
        r, t, c = umeyama(est_xyz_m, ref_xyz_m, with_scale)
        return Alignment(mode, with_scale, r, t, c)
    if mode == "none":
        c = umeyama(est_xyz_m, ref_xyz_m, True)[2] if with_scale else 1.0
        return Alignment(mode, with_scale, np.eye(3), np.zeros(3), c)
    raise TrajectoryError(f"unknown alignment {mode!r} (se2, se3 or none)")
