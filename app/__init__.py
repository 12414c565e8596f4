"""The top of the house: the ``safenav`` command and the stack launcher.

It may import every other package (``safenav``, ``robot``, ``services``,
``sim``); nothing imports it (docs/design.md, checked by tests/test_layout.py).

- :mod:`app.cli` — the ``safenav`` command (``up``, ``experiment``, ``replay``,
  ``localization``, ``certs``).
- :mod:`app.stack` — :class:`~app.stack.Stack`: the router and every service as
  owned processes; kill, restart, wait.
- :mod:`app.monitor` — what the launcher hears on the bus; the live status line.
- :mod:`app.results` — ``results.json`` and ``run.png`` of a run.
- :mod:`app.up` — ``safenav up``: one run to the end.
- :mod:`app.networked` — the Monte Carlo campaign over the network.
- :mod:`app.replay` — ``safenav replay BAG``: the filter offline on a ROS 2 recording
  (its core and figure import only ``robot`` and ``safenav``).
"""
