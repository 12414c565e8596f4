"""Compile (or load from numba's cache) the filter's compiled step before the first step.

:func:`warm_up` runs the kernels of :mod:`robot.safety_filter.fast` a filter runs once,
with the argument types of the onboard step, on a small union of an occupancy and a
polygon field, so that no step compiles. The filter node calls it with its config
before it declares itself alive (the paper's filter compiles only the closed form and
the field's queries, about 4 s): ~1 s with the cache, about a minute without (the
first run after an install or a change of fast.py or of the option declarations; it
says so after :data:`SAY_AFTER_S`). ``python -m robot.safety_filter.warmup`` fills
the cache with every kernel: ``make venv`` (the README's set-up) and the container
image run it. If loading or saving the cache fails, the kernels are compiled again
without it. Where the package's folder is read-only, point ``NUMBA_CACHE_DIR`` at a
writable one (the container image does).
"""

from __future__ import annotations

import logging
import sys
import threading
import time

import numpy as np
from shapely.geometry import box

from robot.safety_filter import braking, fast, variants
from robot.safety_filter.build import build_filter
from robot.safety_filter.config import DECLARED, FilterConfig
from robot.safety_filter.local_field import LocalField
from robot.safety_filter.rcbf import RcbfParams, solve, solve_halfplanes
from safenav.field import DistanceField
from safenav.plantspec import FirstOrderLagSpec
from safenav.sources import Reading

log = logging.getLogger(__name__)


#: When a warm-up still runs after this long (s), the kernels are being compiled: say so.
SAY_AFTER_S = 3.0
#: What compiling took here with an empty cache, on 2 cores (measured 2026-12-23: every
#: kernel 55 s of CPU, 95 s at load 2; the paper's closed form and the field's queries
#: 3.9 s): the estimates the message gives.
COLD_COMPILE_S = {"all": 60, "paper": 5}


def warm_up(config: FilterConfig | None = None) -> float:
    """Compile (or load) the kernels ``config`` runs (None: every kernel; the paper's
    filter needs only the closed form and the field's queries); the time it took (s). If it
    takes longer than :data:`SAY_AFTER_S` (an empty cache: the first run after an install
    or a change of the kernels), a warning says so and how long it will take."""
    which = "paper" if config is not None and config.is_paper else "all"
    exercise = _exercise_paper if which == "paper" else _exercise
    t0 = time.perf_counter()
    done = threading.Event()

    def say() -> None:
        if not done.wait(SAY_AFTER_S):
            log.warning(
                "compiling the filter, first run after an install or a change of its kernels:"
                " about %d s on 2 cores (later runs load the cache in about 1 s)",
                COLD_COMPILE_S[which],
            )

    threading.Thread(target=say, name="warm-up-notice", daemon=True).start()
    try:
        exercise()
    except Exception:
        log.exception("compiled kernels failed with the cache; compiling without it")
        fast.uncache()
        exercise()
    finally:
        done.set()
    return time.perf_counter() - t0


def main() -> int:
    """``python -m robot.safety_filter.warmup``: fill the kernel cache (what ``make venv``
    and the container image run after installing)."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    print(f"filter kernels ready in {warm_up():.1f} s")
    return 0


def _small_field() -> DistanceField:
    """A small union of an occupancy and a polygon field (both kinds' query paths)."""
    grid = np.zeros((20, 20), dtype=bool)
    grid[8:12, 8:12] = True
    occ = DistanceField.from_occupancy(grid, resolution=0.1, origin=(0.0, 0.0))
    poly = DistanceField.from_polygons(
        [box(0.3, 0.3, 0.6, 0.6)], bounds=(0.0, 0.0, 2.0, 2.0), resolution=0.1
    )
    return occ.union(poly)


def _exercise_paper() -> None:
    """What the paper's filter runs: the field's query and the closed form."""
    core = build_filter(FilterConfig(), field=_small_field())
    for xy in ((1.0, 0.25), (0.2, 0.2), (1.5, 1.5)):
        core.step(xy[0], xy[1], (0.4, -0.1))


def _exercise() -> None:
    """Every kernel, once, with the onboard argument types."""
    field = _small_field()
    params = RcbfParams(epsilon=0.1, beta=0.5, gamma=0.1, alpha=1.0, v_max_mps=0.5)
    config = FilterConfig(
        epsilon_m=0.1,
        beta=0.5,
        gamma_m=0.1,
        alpha_per_s=1.0,
        v_max_mps=0.5,
        rate_hz=10.0,
        latency_aware=True,
        sampled_data=True,
        braking=True,
    )
    lag = FirstOrderLagSpec(model="first_order_lag", tau_s=0.3, accel_max_mps2=1.0)
    for constraint in DECLARED.choices("constraint"):
        core = build_filter(config.replace(constraint=constraint), lag, field)
        for xy in ((1.0, 0.25), (0.2, 0.2), (1.5, 1.5)):
            core.step(xy[0], xy[1], (0.4, -0.1), pose_age_s=0.05, v_now=(0.1, 0.0))
    # a polygon footprint and an obstacle source (its local field, then the step with it)
    shaped = config.replace(
        footprint=[[0.2, 0.15], [0.2, -0.15], [-0.2, -0.15], [-0.2, 0.15]],
        sources=[{"name": "scan", "kind": "laser_scan"}],
    )
    scan = Reading(np.array([[0.6, 0.1], [0.1, 0.0]]), 0.02, 0.0)
    for constraint in DECLARED.choices("constraint"):
        core = build_filter(shaped.replace(constraint=constraint), lag, field)
        local = LocalField.build(
            "scan", scan, shaped.footprint_shape, sectors=shaped.obstacle_sectors, reach_m=3.0
        )
        core.set_local_field(local)
        core.step(1.0, 0.25, (0.4, -0.1), pose_age_s=0.05, v_now=(0.1, 0.0), yaw_rad=0.3,
                  source_ages_s=(0.05,))  # fmt: skip
    solve((0.4, -0.1), 0.3, (1.0, 0.0), params)  # the paper's filter
    variants.ball_constraints(field, 1.0, 0.25, 0.1, params)
    variants.local_beta(field, 1.0, 0.25, 0.1)
    solve_halfplanes((0.1, 0.2), [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], [0.2, 0.3, 0.1], params)
    variants.gate(
        field,
        (1.0, 0.25),
        (0.3, 0.0),
        eps_m=0.1,
        gamma_m=0.1,
        v_now=(0.1, 0.0),
        model=braking.LagModel(0.1, 0.3, 1.0),
        certified_before=False,
    )


if __name__ == "__main__":
    sys.exit(main())
