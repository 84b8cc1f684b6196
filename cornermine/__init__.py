"""cornermine: mine corner cases out of driving-video archives (Bolte et al., IV 2019).

The Python API; the ``cornermine`` command is a thin layer over it::

    from cornermine import ScanConfig, scan, read_corpus
    scan(["/data/drives"], "/data/cm_out", ScanConfig(predictor="flow"))
    frames = read_corpus("/data/cm_out")
"""

__version__ = "0.2.0"

from .api import ScanSummary, normalize, scan  # noqa: E402
from .corpus import read_corpus, top_frames  # noqa: E402
from .config import ScanConfig  # noqa: E402
from .errors import CornermineError  # noqa: E402

__all__ = [
    "CornermineError", "ScanConfig", "ScanSummary", "__version__", "normalize",
    "read_corpus", "scan", "top_frames",
]
