"""Sweeps of virtual campaigns on dask.distributed: plan a study before the pilot sits down.

:mod:`~bench.sweep.design` reads a sweep file and expands it into tasks, each keyed and seeded
by a hash of its parameters; :mod:`~bench.sweep.task` runs one task on an embedded simulated
rig and scores its FRFs against the model's exact ones; :mod:`~bench.sweep.engine` sends the
tasks to a dask cluster (a ``LocalCluster`` by default) and files each row as its future
completes; :mod:`~bench.sweep.report` draws error against pilot time.
"""
