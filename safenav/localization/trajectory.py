"""A timestamped position trajectory, the one data type of the package.

Only positions matter for the localization error ``e = x̂ − x`` (m); the
orientation is carried when a file has it but is not used by the analysis.

Timestamps must not go backwards. A pose with the *same* timestamp as the one
before it (real ground truth has them: TUM RGB-D ``freiburg2_desk`` repeats
``1311868229.5760``) is kept as a pose of its own, as evo keeps it: the
association then pairs exactly as evo's nearest-time matching does, so the
statistics agree with evo's APE. :attr:`Trajectory.duplicates` lists them and
the analysis reports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safenav.errors import TrajectoryError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Trajectory:
    """Poses ``(t_s[i], xyz_m[i])``; times non-decreasing, all values finite.

    ``source`` names the file (and topic) the poses came from, for messages.
    ``quat_xyzw`` is ``(N, 4)`` when the source had orientations, else ``None``.
    ``lines`` are the file lines of the poses (text formats), else ``None``.
    ``notes`` say what a user must know about how they were read (a bag cut short: how
    much was recovered).
    """

    t_s: FloatArray
    xyz_m: FloatArray
    source: str = "<memory>"
    quat_xyzw: FloatArray | None = None
    lines: NDArray[np.int64] | None = None
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=np.float64)
        p = np.asarray(self.xyz_m, dtype=np.float64)
        if t.ndim != 1 or p.shape != (t.size, 3):
            raise TrajectoryError(
                f"{self.source}: needs times (N,) and positions (N, 3), got {t.shape} and {p.shape}"
            )
        if t.size == 0:
            raise TrajectoryError(f"{self.source}: no poses")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "xyz_m", p)
        if self.lines is not None:
            object.__setattr__(self, "lines", np.asarray(self.lines, dtype=np.int64))
        check_finite(self.source, t, p, self.lines)
        check_sorted(self.source, t, self.lines)

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def xy_m(self) -> FloatArray:
        """The planar positions ``(N, 2)`` (map frame x, y)."""
        return self.xyz_m[:, :2]

    @property
    def duplicates(self) -> NDArray[np.int64]:
        """Indices of the poses whose timestamp equals their predecessor's."""
        return (np.flatnonzero(np.diff(self.t_s) == 0) + 1).astype(np.int64)

    def where(self, i: int) -> str:
        """``line N`` (text formats) or ``pose i``: how messages name pose ``i``."""
        return _where(i, self.lines)


def _where(i: int, lines: NDArray[np.int64] | None) -> str:
    return f"line {int(lines[i])}" if lines is not None else f"pose {i}"


def check_finite(
    source: str, t_s: FloatArray, xyz_m: FloatArray, lines: NDArray[np.int64] | None = None
) -> None:
    """Raise naming the first pose (its file line, if ``lines`` is given) with NaN or inf."""
    bad = ~(np.isfinite(t_s) & np.all(np.isfinite(xyz_m), axis=1))
    if np.any(bad):
        i = int(np.argmax(bad))
        raise TrajectoryError(
            f"{source}: {_where(i, lines)}: NaN or inf value "
            f"(t={float(t_s[i])!r}, xyz={xyz_m[i].tolist()!r})"
        )


def check_sorted(source: str, t_s: FloatArray, lines: NDArray[np.int64] | None = None) -> None:
    """Raise naming the first timestamp that goes back in time (equal ones are allowed)."""
    d = np.diff(t_s)
    if np.any(d < 0):
        i = int(np.argmax(d < 0)) + 1
        raise TrajectoryError(
            f"{source}: {_where(i, lines)}: timestamps go backwards "
            f"({float(t_s[i - 1])!r} then {float(t_s[i])!r}); sort the file by time"
        )
