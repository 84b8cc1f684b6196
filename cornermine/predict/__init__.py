"""Predictors: the n previous frames -> a prediction x_hat_t of the current one.

``base`` holds the protocol, the history windows and ``last``; ``flow`` the optical-flow
predictors (``flow``, ``flow-splat``); ``registry`` turns a ``--predictor`` spec into a
predictor, naming the learned ones' loaders as ``"module:function"`` strings so that this
package never imports :mod:`cornermine.models`.
"""
