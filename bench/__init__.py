"""The bench service core.

Configuration, clocks, the run engine, MCAP recording, the catalog, the REST API, the `bench`
command and reports live here. Its subpackage :mod:`bench.analysis` is a leaf that needs only
numpy and scipy: the Welch FRF estimators, the lever model, the BDFT decomposition and the
stepped-sine estimator, which every other part of the project (the simulated rig included) may
use.
"""

__version__ = "0.1.0"
