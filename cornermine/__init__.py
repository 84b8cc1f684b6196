"""cornermine: mine corner cases out of driving-video archives (Bolte et al., IV 2019).

The Python API; the ``cornermine`` command is a thin layer over it::

    from cornermine import ScanConfig, scan, read_corpus
    scan(["/data/drives"], "/data/cm_out", ScanConfig(predictor="flow"), ScanOptions(prune=True))
    frames = read_corpus("/data/cm_out")

Each name is imported when first used (PEP 562), so ``import cornermine`` and the CLI's
``--help`` import no torch, OpenCV or pandas.
"""

from typing import TYPE_CHECKING

from cornermine.lazy import lazy_exports
from cornermine.version import __version__

if TYPE_CHECKING:  # the names below, for type checkers and the layer checks
    from cornermine.api import ScanSummary, normalize, scan
    from cornermine.config import ScanConfig, ScanOptions
    from cornermine.corpus.read import read_corpus, top_frames
    from cornermine.errors import CornermineError

# name -> the module that defines it (tests/unit/test_lazy_exports.py checks the block above)
_EXPORTS = {
    "ScanSummary": "cornermine.api", "normalize": "cornermine.api", "scan": "cornermine.api",
    "ScanConfig": "cornermine.config", "ScanOptions": "cornermine.config",
    "read_corpus": "cornermine.corpus.read", "top_frames": "cornermine.corpus.read",
    "CornermineError": "cornermine.errors",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "CornermineError", "ScanConfig", "ScanOptions", "ScanSummary", "__version__", "normalize",
    "read_corpus", "scan", "top_frames",
]
