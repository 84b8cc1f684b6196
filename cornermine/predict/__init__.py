"""Predictors: the n previous frames -> a prediction x_hat_t of the current one.

``base`` holds the protocol, the history windows and ``last``; ``flow`` the optical-flow
predictors (``flow``, ``flow-splat``); ``predae``, ``prednet`` and ``flowres`` the learned
ones (their checkpoints and loading from :mod:`cornermine.models`); ``registry`` turns a
``--predictor`` spec into a predictor, naming the builders as ``"module:function"`` strings so
that torch's model code loads only when a learned predictor is asked for.
"""
