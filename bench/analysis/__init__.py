"""Signal processing and physics of the bench, as pure functions over numpy arrays.

This leaf depends only on numpy, scipy and pydantic: `frf` (Welch spectra, H1/H2/Hv and their
confidence bounds, one-shot and streaming), `lever` (the collective lever's linear model),
`decomposition` (H_ADM and the reconstructed H_BDFT, and their comparison with a direct
measurement) and `stepped_sine` (the steady-state harmonic estimator of the numerical tests).
"""

from bench.analysis.decomposition import Comparison, Decomposition, compare, decompose
from bench.analysis.frf import FRF, Channel, WelchAccumulator, estimate
from bench.analysis.lever import LeverParams
from bench.analysis.stepped_sine import SteppedSineResult, stepped_sine

__all__ = [
    "FRF",
    "Channel",
    "Comparison",
    "Decomposition",
    "LeverParams",
    "SteppedSineResult",
    "WelchAccumulator",
    "compare",
    "decompose",
    "estimate",
    "stepped_sine",
]
