"""cornermine: mine corner cases out of driving-video archives (Bolte et al., IV 2019).

The Python API; the ``cornermine`` command is a thin layer over it::

    from cornermine import ScanConfig, scan, read_corpus
    scan(["/data/drives"], "/data/cm_out", ScanConfig(predictor="flow"), ScanOptions(prune=True))
    frames = read_corpus("/data/cm_out")
"""

from cornermine.api import ScanSummary, normalize, scan  # noqa: E402
from cornermine.config import ScanConfig, ScanOptions  # noqa: E402
from cornermine.corpus.read import read_corpus, top_frames  # noqa: E402
from cornermine.errors import CornermineError  # noqa: E402
from cornermine.version import __version__  # noqa: E402

__all__ = [
    "CornermineError", "ScanConfig", "ScanOptions", "ScanSummary", "__version__", "normalize",
    "read_corpus", "scan", "top_frames",
]
