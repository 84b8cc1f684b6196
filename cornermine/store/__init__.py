"""The output folder OUT and everything written to it.

``layout`` names the files of OUT and the tool marker, and checks that a folder is an OUT;
``files`` writes atomically; ``tables`` reads and writes the Parquet score tables, their
parts and the errors table; ``index`` caches the identity of done videos; ``runs`` is the
runs log; ``lock`` keeps one writer per OUT; ``names`` carries file names, which are bytes,
losslessly through Parquet, JSON and the views.
"""
