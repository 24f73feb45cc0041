"""Signal processing and physics of the bench, as pure functions over numpy arrays.

This leaf depends only on numpy, scipy and pydantic: `band` (the default excitation band), `frf` (Welch spectra, H1/H2/Hv and their
confidence bounds, one-shot and streaming), `lever` (the collective lever's linear model),
`decomposition` (H_ADM and the reconstructed H_BDFT, and their comparison with a direct
measurement) and `stepped_sine` (the steady-state harmonic estimator of the numerical tests).
"""

from importlib import import_module

#: each name, and the module it comes from: loaded when first asked for, so that a module of
#: the package (the lever's parameters, in the simulated rig's process) loads alone
_EXPORTS = {
    "Comparison": "decomposition", "Decomposition": "decomposition", "compare": "decomposition",
    "decompose": "decomposition", "FRF": "frf", "Channel": "frf", "WelchAccumulator": "frf",
    "estimate": "frf", "LeverParams": "lever", "SteppedSineResult": "stepped_sine",
    "stepped_sine": "stepped_sine",
}

__all__ = ["FRF", "Channel", "Comparison", "Decomposition", "LeverParams", "SteppedSineResult",
           "WelchAccumulator", "compare", "decompose", "estimate", "stepped_sine"]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(f"analysis.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'analysis' has no attribute {name!r}")
