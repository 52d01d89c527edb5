"""Gain tuning (``offboard tune``) and Monte Carlo robustness sweeps (``offboard sweep``).

One simulation is a picklable :class:`~offboard.tune.evaluate.SimTask`; a worker turns it into
figures and a cost (:mod:`offboard.tune.cost`). Executors (:mod:`offboard.tune.executors`) spread
tasks over local processes or a Ray cluster without changing the results: every random draw is
seeded by the task itself. :mod:`offboard.tune.study` drives an optuna study stored in a journal
file (resumable); :mod:`offboard.tune.sweep` samples the uncertainties of a real flight.
"""
