"""The corpus: every scored frame of OUT, normalised, and what is read from it.

``build`` writes ``corpus.parquet`` from the stored eps' (``inventory``: the tables'
facts; ``scaling``: one table normalised); ``registry`` names the normalisation modes;
``meta`` is the corpus metadata, typed; ``modes`` holds their arithmetic and defaults;
``extremes`` computes the statistics a mode scales by (per table, per group); ``groups``
is ``--group-by``; ``read`` is every read of OUT after a scan; ``events`` turns frame
scores into events; ``migrate`` converts an OUT of cornermine 0.1.
"""
