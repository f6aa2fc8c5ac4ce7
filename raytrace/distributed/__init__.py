"""Batches, here or on Dask: jobs.py (the job file), tasks.py (a worker's frame task and scene
cache), runner.py (planning and running a batch; turntable frames on a cluster), cluster.py."""
