"""``cornermine train``: self-supervised training of the learned predictors.

Rooms: ``run`` (the API and the paper's autoencoder recipe), ``config`` (``TrainConfig``,
no torch), ``prednet`` (the PredNet recipe), ``flowres`` (the flow-residual recipe),
``samples`` (streaming training windows out of an archive).
"""
