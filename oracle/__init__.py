"""Test oracles: implementations the product's code is checked against, outside the wheel.

:mod:`oracle.safety_filter` is the filter options' step as it was before it was compiled
(pure Python and numpy, the half-plane solver by full enumeration, scipy's NNLS): the
reference of the equivalence tests (tests/robot/safety_filter/test_fast.py) and of
``benchmarks/bench_step.py``. It lives here, beside ``benchmarks/`` and ``tests/``, not in
``robot/``: nothing onboard runs it, so it is not shipped in the wheel (pyproject's
packages are ``safenav*``, ``robot*``, ``services*``, ``sim*``, ``app*``) and the product
does not import ``scipy.optimize`` (tests/test_layout.py checks both).
"""
