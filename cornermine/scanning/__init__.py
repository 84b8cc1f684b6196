"""A scan: what a run must do, one video's work, the whole run, and where it runs.

``plan`` decides per video (unchanged, moved, copied, failed, pruned); ``worker`` takes one
video through decode -> segment -> predict -> score -> store, chunk by chunk in ``pipeline``,
from a ``jobs.Job`` and ``jobs.Task`` to a ``jobs.Outcome``; ``run`` is a whole scan under
the lock; ``executors`` run workers locally or on Ray; ``prefetch`` decodes ahead in a
thread; ``status`` reads what OUT holds without the lock.
"""
