"""Many solves: goal windings, a parallel multi-start and the mode atlas, on Dask.

Task functions are pure and keyed by their inputs (:mod:`.tasks`); results are written per
task to a store (:mod:`.store`) that the next run reads first; the client side cancels its
futures on an interrupt.
"""
