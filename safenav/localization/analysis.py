r"""The analysis: associate, align, error series, statistics, ε.

The error is :math:`e_k = T(\hat x_k) - x_k` (m, reference frame), with
:math:`T` the alignment of the estimate onto the reference. For SE(2) it is
planar (x, y); otherwise it has all three components, which makes ``‖e‖``
the translation part of evo's APE for the same association and alignment.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from safenav.localization.align import Alignment, AlignMode, align
from safenav.localization.stats import (
    EpsilonRecommendation,
    EpsilonRule,
    ErrorStats,
    error_stats,
    recommend_epsilon,
)
from safenav.localization.sync import Association, associate
from safenav.localization.trajectory import Trajectory

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

DEFAULT_LEVELS_M = (0.10, 0.15, 0.25)
#: What the analysis does with a pose whose timestamp repeats its predecessor's.
DUPLICATE_RULE = (
    "kept as a pose of its own, as evo does (each paired by evo's nearest-time rule: "
    "a stamp at or after the repeated time goes to the later pose, one before it to the earlier)"
)


def duplicate_stamps(tr: Trajectory) -> dict[str, Any]:
    """``{"count", "first": [{"where", "t_s"}, …] (at most 5), "rule"}`` for ``tr``."""
    idx = tr.duplicates
    return {
        "count": int(idx.size),
        "first": [{"where": tr.where(int(i)), "t_s": float(tr.t_s[i])} for i in idx[:5]],
        "rule": DUPLICATE_RULE if idx.size else None,
    }


@dataclass(frozen=True)
class Analysis:
    """Everything the analysis computed; arrays are per associated pair."""

    reference: Trajectory
    estimate: Trajectory
    association: Association
    alignment: Alignment
    t_s: FloatArray
    ref_xyz_m: FloatArray
    est_aligned_xyz_m: FloatArray
    error_m: FloatArray
    error_norm_m: FloatArray
    stats: ErrorStats
    epsilon: EpsilonRecommendation

    @property
    def planar(self) -> bool:
        return self.alignment.mode == "se2"

    def results(self) -> dict[str, Any]:
        """The ``results.json`` record."""
        a = self.alignment
        return {
            **self.stats.as_dict(),
            **self.epsilon.as_dict(),
            "reference": self.reference.source,
            "estimate": self.estimate.source,
            "n_reference_poses": len(self.reference),
            "n_estimate_poses": len(self.estimate),
            "max_diff_s": self.association.max_diff_s,
            "t_start_s": float(self.t_s[0]),
            "duration_s": float(self.t_s[-1] - self.t_s[0]),
            "alignment": {
                "mode": a.mode,
                "scale_corrected": a.with_scale,
                "rotation": a.rotation.tolist(),
                "translation_m": a.translation_m.tolist(),
                "scale": a.scale,
                "description": a.describe(),
            },
            "error_dimensions": 2 if self.planar else 3,
            "duplicate_stamps": {
                "reference": duplicate_stamps(self.reference),
                "estimate": duplicate_stamps(self.estimate),
            },
        }


def analyze(
    reference: Trajectory,
    estimate: Trajectory,
    *,
    max_diff_s: float = 0.01,
    align_mode: AlignMode = "se2",
    with_scale: bool = False,
    rule: EpsilonRule | None = None,
    levels_m: Sequence[float] = DEFAULT_LEVELS_M,
) -> Analysis:
    """Associate by time, align, and summarise the position error (see the module doc)."""
    assoc = associate(reference, estimate, max_diff_s)
    ref = reference.xyz_m[assoc.i_ref]
    est = estimate.xyz_m[assoc.i_est]
    al = align(est, ref, align_mode, with_scale)
    log.info("%s", al.describe())
    est_al = al.apply(est)
    d = 2 if align_mode == "se2" else 3
    err = est_al[:, :d] - ref[:, :d]
    r = np.sqrt(np.sum(err * err, axis=1))
    t = estimate.t_s[assoc.i_est]
    return Analysis(
        reference=reference,
        estimate=estimate,
        association=assoc,
        alignment=al,
        t_s=t,
        ref_xyz_m=ref,
        est_aligned_xyz_m=est_al,
        error_m=err,
        error_norm_m=r,
        stats=error_stats(t, r, levels_m),
        epsilon=recommend_epsilon(r, rule or EpsilonRule()),
    )
