"""A scan: what a run must do, one video's work, the whole run, and where it runs.

``plan`` decides per video (unchanged, moved, copied, failed, pruned); ``worker`` takes one
video through decode -> segment -> predict -> score -> store; ``run`` is a whole scan under
the lock; ``executors`` run workers locally or on Ray; ``prefetch`` decodes ahead in a
thread; ``status`` reads what OUT holds without the lock.
"""
