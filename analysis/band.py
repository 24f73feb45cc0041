"""The bench's default excitation band, in a module of its own: the test definitions read it
without loading the estimators (and numpy and scipy with them)."""

__all__ = ["DEFAULT_BAND_HZ"]

#: Default excitation band of the bench, Hz (both ends are lines of the estimate).
DEFAULT_BAND_HZ: tuple[float, float] = (0.5, 7.5)
