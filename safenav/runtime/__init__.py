"""The node runtime every process of the stack shares (services, onboard nodes, the world).

- :mod:`safenav.runtime.config` — configs at the edges: YAML, pydantic → ConfigError,
  scenario sections, layers, numeric flags.
- :mod:`safenav.runtime.options` — the common bus options and :func:`open_bus`.
- :mod:`safenav.runtime.main` — the one run loop and the one command-line entry.
- :mod:`safenav.runtime.node` — :class:`NodeBase`, the one node lifecycle.
- :mod:`safenav.runtime.intake` — inputs (Inbox, Intake) and offloaded work.
- :mod:`safenav.runtime.stack` — the ``stack:`` section: timeouts of the onboard nodes.
"""
