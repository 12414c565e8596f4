r"""The simulator's localization error models: the estimate is ``x̂ = x + e(t)``.

Every model has ``reset(seed)`` and ``sample(t_s, dt_s) -> (ex, ey)`` (m, map
frame; :class:`ErrorModel`), is deterministic for a given seed and, where it
has a bound, keeps ``‖e‖ ≤ ε`` exactly (the RCBF's assumption):

- :class:`ConstantBias` — a constant offset (the paper's ``e = (0, −ε)``);
- :class:`BoundedRandomWalk` — a random walk projected onto the ε-disc;
- :class:`ReplayError` — a recorded series, interpolated, optionally clipped;
- :class:`ClippedOU` — fitted from a measured series (below).

:class:`ClippedOU` is a 2-D Ornstein–Uhlenbeck process, one independent axis
each, sampled exactly on the simulator's step and clipped radially at ε:

.. math::

    e_{k+1} = \Pi_\varepsilon\big(\mu + \phi\,(e_k - \mu) + s\sqrt{1-\phi^2}\,n_k\big),
    \quad \phi = e^{-\Delta t/\tau},\ n_k \sim \mathcal N(0, I)

with per-axis mean :math:`\mu` (m), stationary spread :math:`s` (m) and time
constant :math:`\tau` (s). :func:`fit_ou` estimates them from a series
``(t_s, ex_m, ey_m)`` (resampled onto a uniform grid of its median step):
:math:`\mu`, :math:`s` are the sample mean and standard deviation and
:math:`\tau = -\Delta t / \ln \rho_1` from the lag-1 autocorrelation
:math:`\rho_1`.

:func:`make_error_model` is a scenario's model (its ``localization:`` section), for the
in-process loop (:mod:`sim.run`) and the world node (:mod:`sim.world_node`) alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from safenav.errors import ConfigError
from safenav.localization.analysis import analyze
from safenav.localization.readers import read_trajectory
from sim.scenario import (
    ConstantBiasSpec,
    FittedOuSpec,
    NoErrorSpec,
    RandomWalkSpec,
    ReplaySpec,
    Scenario,
)

FloatArray = NDArray[np.float64]


class ErrorModel(Protocol):
    """Produces the localization error ``e(t)`` (m, map frame)."""

    def reset(self, seed: int) -> None:
        """Restart the realisation; the same seed gives the same series."""

    def sample(self, t_s: float, dt_s: float) -> tuple[float, float]:
        """The error at time ``t_s``; called once per step of ``dt_s`` in time order."""


@dataclass
class ConstantBias:
    """A constant offset, e.g. the paper's ``e = (0, −ε)``."""

    bias_m: tuple[float, float]

    def reset(self, seed: int) -> None:
        del seed

    def sample(self, t_s: float, dt_s: float) -> tuple[float, float]:
        del t_s, dt_s
        return self.bias_m


@dataclass
class BoundedRandomWalk:
    """A random walk ``e_{k+1} = Π(e_k + σ·√dt·n_k)``, ``n_k ~ N(0, I)``.

    ``Π`` projects onto the disc ``‖e‖ ≤ ε`` (radial clip), so the bound holds
    at every sample. ``sigma_m_per_sqrt_s`` is the diffusion scale (m/√s).
    """

    epsilon_m: float
    sigma_m_per_sqrt_s: float
    seed: int = 0

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._e = (0.0, 0.0)

    def reset(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._e = (0.0, 0.0)

    def sample(self, t_s: float, dt_s: float) -> tuple[float, float]:
        del t_s
        nx, ny = self._rng.standard_normal(2)
        s = self.sigma_m_per_sqrt_s * math.sqrt(dt_s)
        ex, ey = self._e[0] + s * float(nx), self._e[1] + s * float(ny)
        n = math.hypot(ex, ey)
        if n > self.epsilon_m:
            ex, ey = ex * self.epsilon_m / n, ey * self.epsilon_m / n
        self._e = (ex, ey)
        return self._e


@dataclass
class ReplayError:
    """Replays a recorded error series ``(t_s, ex_m, ey_m)``, linearly interpolated.

    Times past the end hold the last sample. ``clip_m`` (if set) clips the
    replayed error radially, so a recording can be used with a chosen ε.
    """

    t_s: FloatArray
    e_m: FloatArray
    clip_m: float | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        e = np.asarray(self.e_m, dtype=float)
        if t.ndim != 1 or e.shape != (t.size, 2) or t.size < 1:
            raise ConfigError("replay series needs times (N,) and errors (N, 2)", field="replay")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(e))):
            raise ConfigError("replay series contains NaN or inf", field="replay")
        if np.any(np.diff(t) <= 0):
            raise ConfigError("replay times must be strictly increasing", field="replay")
        self.t_s, self.e_m = t - t[0], e

    def reset(self, seed: int) -> None:
        del seed

    def sample(self, t_s: float, dt_s: float) -> tuple[float, float]:
        del dt_s
        ex = float(np.interp(t_s, self.t_s, self.e_m[:, 0]))
        ey = float(np.interp(t_s, self.t_s, self.e_m[:, 1]))
        if self.clip_m is not None:
            n = math.hypot(ex, ey)
            if n > self.clip_m:
                ex, ey = ex * self.clip_m / n, ey * self.clip_m / n
        return ex, ey


@dataclass(frozen=True)
class OuFit:
    """Fitted parameters per axis (x, y): mean (m), spread (m), time constant (s)."""

    mean_m: tuple[float, float]
    std_m: tuple[float, float]
    tau_s: tuple[float, float]
    dt_s: float
    n: int


def load_error_series(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """Read a CSV ``t_s, ex_m, ey_m`` (one header row), as written by
    ``safenav localization analyze --out``. Returns ``t_s (N,)``, ``e_m (N, 2)``."""
    p = Path(path)
    try:
        data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read error series: {exc}", source=p) from None
    if data.shape[1] < 3 or data.shape[0] < 1:
        raise ConfigError("needs columns t_s, ex_m, ey_m and at least one row", source=p)
    return data[:, 0], data[:, 1:3]


def fit_ou(t_s: FloatArray, e_m: FloatArray, *, source: str | Path | None = None) -> OuFit:
    """Fit mean, spread and time constant per axis (see the module docstring)."""
    t = np.asarray(t_s, dtype=np.float64)
    e = np.asarray(e_m, dtype=np.float64)
    if t.ndim != 1 or e.shape != (t.size, 2):
        raise ConfigError("error series needs times (N,) and errors (N, 2)", source=source)
    if t.size < 10:
        raise ConfigError(
            "error series too short to fit (needs ≥ 10 samples)", source=source, value=t.size
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(e))):
        raise ConfigError("error series contains NaN or inf", source=source)
    if np.any(np.diff(t) <= 0):
        raise ConfigError("error series times must be strictly increasing", source=source)
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    mean, std, tau = [], [], []
    for j in range(2):
        x = np.interp(grid, t, e[:, j])
        mu = float(np.mean(x))
        xc = x - mu
        var = float(np.mean(xc * xc))
        if var <= 0.0:
            raise ConfigError(
                f"error series axis {'xy'[j]} is constant; nothing to fit", source=source
            )
        rho = float(np.mean(xc[1:] * xc[:-1])) / var
        if not 0.0 < rho < 1.0:
            raise ConfigError(
                f"lag-1 autocorrelation of axis {'xy'[j]} is {rho:.3f}; an OU fit needs "
                "0 < ρ < 1 (series too noisy or sampled too coarsely)",
                source=source,
            )
        mean.append(mu)
        std.append(math.sqrt(var))
        tau.append(-dt / math.log(rho))
    return OuFit((mean[0], mean[1]), (std[0], std[1]), (tau[0], tau[1]), dt, int(grid.size))


@dataclass
class ClippedOU:
    """A 2-D OU error clipped radially at ``epsilon_m`` (see the module docstring).

    The first sample is drawn from the stationary distribution (then clipped).
    """

    epsilon_m: float
    tau_s: tuple[float, float]
    std_m: tuple[float, float]
    mean_m: tuple[float, float] = (0.0, 0.0)
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.epsilon_m) and self.epsilon_m > 0):
            raise ConfigError("must be > 0", field="epsilon_m", value=self.epsilon_m)
        for name in ("tau_s", "std_m"):
            v = getattr(self, name)
            if len(v) != 2 or not all(math.isfinite(x) and x > 0 for x in v):
                raise ConfigError("needs two values > 0 (x, y)", field=name, value=v)
        self.reset(self.seed)

    @classmethod
    def from_fit(cls, fit: OuFit, epsilon_m: float, seed: int = 0) -> ClippedOU:
        return cls(epsilon_m, fit.tau_s, fit.std_m, fit.mean_m, seed)

    def reset(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._z = self._rng.standard_normal((0, 2))
        self._k = 0
        self._e: tuple[float, float] | None = None
        self._phi_dt = math.nan
        self._phi = (0.0, 0.0)
        self._q = (0.0, 0.0)

    def _normal(self) -> tuple[float, float]:
        if self._k >= self._z.shape[0]:
            self._z = self._rng.standard_normal((4096, 2))
            self._k = 0
        zx, zy = self._z[self._k]
        self._k += 1
        return float(zx), float(zy)

    def sample(self, t_s: float, dt_s: float) -> tuple[float, float]:
        del t_s
        zx, zy = self._normal()
        (mx, my), (sx, sy) = self.mean_m, self.std_m
        if self._e is None:
            ex, ey = mx + sx * zx, my + sy * zy
        else:
            if dt_s != self._phi_dt:
                dt = max(dt_s, 0.0)
                px, py = math.exp(-dt / self.tau_s[0]), math.exp(-dt / self.tau_s[1])
                self._phi_dt, self._phi = dt_s, (px, py)
                self._q = (sx * math.sqrt(1.0 - px * px), sy * math.sqrt(1.0 - py * py))
            (px, py), (qx, qy) = self._phi, self._q
            ex = mx + px * (self._e[0] - mx) + qx * zx
            ey = my + py * (self._e[1] - my) + qy * zy
        n = math.hypot(ex, ey)
        if n > self.epsilon_m:
            ex, ey = ex * self.epsilon_m / n, ey * self.epsilon_m / n
        self._e = (ex, ey)
        return ex, ey


def fitted_ou_from_file(path: str | Path, epsilon_m: float, seed: int = 0) -> ClippedOU:
    """The clipped OU model fitted to the error series in ``path`` (CSV ``t_s, ex_m, ey_m``)."""
    t, e = load_error_series(path)
    return ClippedOU.from_fit(fit_ou(t, e, source=path), epsilon_m, seed)


# --- a scenario's error model ------------------------------------------------------------


def fit_error_model(scn: Scenario) -> OuFit | None:
    """The OU fit of a ``fitted_ou`` scenario (from an error series or a trajectory pair)."""
    spec = scn.localization
    if not isinstance(spec, FittedOuSpec):
        return None
    src = scn.resolve(spec.file)
    if spec.reference is None:
        t, e = load_error_series(src)
        return fit_ou(t, e, source=src)
    ref = scn.resolve(spec.reference)
    a = analyze(read_trajectory(ref), read_trajectory(src))
    return fit_ou(a.t_s, a.error_m[:, :2], source=src)


def make_error_model(
    scn: Scenario, fit: OuFit | None = None, bias_m: tuple[float, float] | None = None
) -> ErrorModel:
    """The scenario's error model (``fit``: a precomputed OU fit; ``bias_m``: overrides a
    constant bias)."""
    spec = scn.localization
    if isinstance(spec, ConstantBiasSpec):
        return ConstantBias(spec.bias_m if bias_m is None else bias_m)
    if isinstance(spec, RandomWalkSpec):
        return BoundedRandomWalk(spec.epsilon_m, spec.sigma_m_per_sqrt_s, seed=scn.run.seed)
    if isinstance(spec, ReplaySpec):
        t, e = load_error_series(scn.resolve(spec.file))
        return ReplayError(t, e, clip_m=spec.clip_m)
    if isinstance(spec, FittedOuSpec):
        fit = fit or fit_error_model(scn)
        assert fit is not None
        return ClippedOU.from_fit(fit, spec.epsilon_m, seed=scn.run.seed)
    assert isinstance(spec, NoErrorSpec)
    return ConstantBias((0.0, 0.0))
