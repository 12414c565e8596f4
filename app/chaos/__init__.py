"""The chaos campaign: the networked stack under seeded fault schedules.

:mod:`~app.chaos.schedule` (the schedule as data, drawn from a seed),
:mod:`~app.chaos.driver` (fires it on a running stack, undoes it always),
:mod:`~app.chaos.hog` (the CPU hog process), :mod:`~app.chaos.analysis`
(what each event did), :mod:`~app.chaos.report` (the table per fault kind, the
figure), :mod:`~app.chaos.campaign` (``safenav experiment chaos``: resumable
runs, replay).
"""
