r"""When the recommended ε should not be trusted: the checks behind the analysis' warnings.

The figure is a statistic of the associated, aligned errors; it misleads when

- **too few pairs**: fewer than ``min_pairs`` (default 100). With n independent errors
  the next one exceeds their maximum with probability :math:`1/(n+1)` (1 % at 100),
  and real errors are correlated in time, so fewer pairs are worth even less; with a
  handful the alignment (3 parameters in SE(2)) also absorbs the error itself
  (3 poses: a 36° rotation, ε = 0.01 m);
- **too few of the poses paired**: fewer than ``min_paired_fraction`` (0.9) of the
  shorter trajectory found a partner within ``max_diff``: the two do not cover the
  same time (a reference 20 s off: 382 of 582), or one is sparser than the other;
- **the inputs are identical**: every associated position the same (the estimate
  given as its own reference: ε = 0 m);
- **the fitted rotation is not determined by the data**: its standard error
  :math:`σ_θ ≈ σ / \sqrt{\sum_i \|x_i - \bar x\|^2}` (σ the residual per axis,
  :math:`\sqrt{\sum \|e_i\|^2 / (d\,n - p)}` with d dimensions and p parameters) above
  ``max_rotation_se_deg`` (1°): the poses span too small an area for their error;
- **the fitted rotation or offset is out of the bounds the user gives**
  (``max_rotation_deg``, ``max_offset_m``; none by default, since a motion-capture
  frame may be anywhere): with both trajectories in one frame (the map) a large
  alignment is a systematic error of the estimate that the alignment removed — the
  filter gets the estimate unaligned.

:func:`check` returns one :class:`TrustWarning` per failed check, each saying what would
make the figure trustworthy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from safenav.errors import ConfigError

if TYPE_CHECKING:
    from safenav.localization.analysis import Analysis


@dataclass(frozen=True)
class Limits:
    """The checks' thresholds (see the module docstring)."""

    min_pairs: int = 100
    min_paired_fraction: float = 0.9
    max_rotation_se_deg: float = 1.0
    max_rotation_deg: float | None = None
    max_offset_m: float | None = None

    def __post_init__(self) -> None:
        if not self.min_pairs >= 1:
            raise ConfigError("must be ≥ 1", field="--min-pairs", value=self.min_pairs)
        if not 0.0 <= self.min_paired_fraction <= 1.0:
            raise ConfigError(
                "must be a fraction in [0, 1]",
                field="--min-paired-fraction",
                value=self.min_paired_fraction,
            )
        for name, v in (
            ("--max-rotation-se-deg", self.max_rotation_se_deg),
            ("--max-rotation-deg", self.max_rotation_deg),
            ("--max-offset-m", self.max_offset_m),
        ):
            if v is not None and not (math.isfinite(v) and v >= 0.0):
                raise ConfigError("must be a finite value ≥ 0", field=name, value=v)


@dataclass(frozen=True)
class TrustWarning:
    """One reason not to trust the figure: ``check`` (its name), what was found, and what
    would make the figure trustworthy."""

    check: str
    found: str
    remedy: str

    def text(self) -> str:
        return f"{self.found}: {self.remedy}"

    def as_dict(self) -> dict[str, Any]:
        return {"check": self.check, "found": self.found, "remedy": self.remedy}


def rotation_se_deg(a: Analysis) -> float:
    """The standard error of the fitted rotation (deg; see the module docstring); 0 without
    a rotation fitted."""
    if a.alignment.mode == "none":
        return 0.0
    d = a.error_m.shape[1]
    est = a.estimate.xyz_m[a.association.i_est][:, :d]
    n = len(est)
    p = 3 if d == 2 else 6
    dof = d * n - p
    if dof <= 0:
        return math.inf
    sigma = math.sqrt(float(np.sum(a.error_m**2)) / dof)
    spread = float(np.sum((est - est.mean(axis=0)) ** 2))
    return math.degrees(sigma / math.sqrt(spread)) if spread > 0 else math.inf


def check(a: Analysis, limits: Limits | None = None) -> list[TrustWarning]:
    """The warnings of one analysis (empty: nothing found against the figure)."""
    lim = limits or Limits()
    out: list[TrustWarning] = []
    n = a.stats.n
    base = min(len(a.estimate), len(a.reference))
    if n < lim.min_pairs:
        out.append(TrustWarning(
            "too_few_pairs",
            f"only {n} associated pairs (fewer than {lim.min_pairs})",
            f"record longer or at a higher rate, to at least {lim.min_pairs} pairs (with n"
            " independent errors the next exceeds their maximum with probability 1/(n + 1),"
            " and a few pairs let the alignment absorb the error)",
        ))  # fmt: skip
    frac = n / base if base else 0.0
    if frac < lim.min_paired_fraction:
        e, r = a.estimate.t_s, a.reference.t_s
        overlap = max(0.0, min(e[-1], r[-1]) - max(e[0], r[0]))
        span = min(e[-1] - e[0], r[-1] - r[0])
        out.append(TrustWarning(
            "few_paired",
            f"only {n} of the {base} poses of the shorter trajectory paired up"
            f" ({100 * frac:.1f} % < {100 * lim.min_paired_fraction:g} %; the two overlap"
            f" {overlap:.1f} s of {span:.1f} s)",
            "give a reference that covers the estimate's whole time on the same clock (shift"
            " its stamps if the clocks differ), or raise --max-diff to the slower one's period",
        ))  # fmt: skip
    ref = a.reference.xyz_m[a.association.i_ref]
    est = a.estimate.xyz_m[a.association.i_est]
    if np.array_equal(ref, est):
        out.append(TrustWarning(
            "identical",
            f"the estimate and the reference are the same positions at all {n} pairs"
            f" ({a.estimate.source} and {a.reference.source})",
            "ε = 0 says nothing: give the ground truth (motion capture, the simulator's true"
            " pose) as --reference",
        ))  # fmt: skip
    se = rotation_se_deg(a)
    if se > lim.max_rotation_se_deg:
        out.append(TrustWarning(
            "rotation_undetermined",
            f"the fitted rotation ({a.alignment.rotation_deg:.1f}°) is not determined"
            f" by the data: its standard error is {se:.3g}° (more than"
            f" {lim.max_rotation_se_deg:g}°)",
            "record over a larger area or longer; if both are in one frame, --align none",
        ))  # fmt: skip
    rot = a.alignment.rotation_deg
    off = float(np.linalg.norm(a.alignment.translation_m))
    bounds = [(lim.max_rotation_deg, rot, "°", "rotation"), (lim.max_offset_m, off, " m", "offset")]
    for bound, v, unit, what in bounds:
        if bound is not None and v > bound:
            out.append(TrustWarning(
                f"{what}_out_of_bounds",
                f"the fitted {what} is {v:.3g}{unit} (more than --max-{what}"
                f"{'-deg' if what == 'rotation' else '-m'} {bound:g}{unit})",
                "the estimate's frame differs from the reference's: the alignment removed a"
                " systematic error the filter would see; put both in one frame (the map), or"
                " drop the bound if the reference's frame is its own (motion capture)",
            ))  # fmt: skip
    return out
