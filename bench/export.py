"""FRF JSON to Universal File Format dataset 58 (the format modal and vibration tools import).

One dataset per FRF: function type 4 (frequency response function), evenly spaced abscissa
in Hz from the FRF's first line, complex ordinate ``hv`` in the FRF's own units (output per
input), response and reference named after the measured channels. Written with ``pyuff``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pyuff

from analysis.frf import FRF

__all__ = ["frf_to_uff", "write_uff"]

_FUNC_FRF = 4  # UFF 58 function type: frequency response function
_SPEC_FREQ = 18  # abscissa data type: frequency
_SPEC_GENERAL = 0  # unknown / general units (the labels say what they are)


def _dataset(frf: FRF, title: str) -> dict:
    f = frf.freq_hz
    if f.size > 1 and not np.allclose(np.diff(f), f[1] - f[0]):
        raise ValueError("UFF 58 needs evenly spaced lines")
    out = frf.output[0]
    return pyuff.prepare_58(
        binary=0, id1=title[:80], id2=f"Hv, {frf.n_averages} averages of {frf.record_s:g} s",
        id3=f"{out.name} / {frf.input.name}", id4="bdft-bench", id5="",
        func_type=_FUNC_FRF, ver_num=0, load_case_id=0,
        rsp_ent_name=out.name[:10], rsp_node=1, rsp_dir=3,
        ref_ent_name=frf.input.name[:10], ref_node=1, ref_dir=3,
        abscissa_spacing=1, abscissa_min=float(f[0]),
        abscissa_inc=float(f[1] - f[0]) if f.size > 1 else 0.0,
        abscissa_spec_data_type=_SPEC_FREQ, abscissa_axis_units_lab="Hz",
        ordinate_spec_data_type=_SPEC_GENERAL,
        ordinate_axis_units_lab=f"{out.unit}/{frf.input.unit}"[:20],
        orddenom_spec_data_type=_SPEC_GENERAL,
        data=np.asarray(frf.hv, dtype=complex), x=f.astype(float))


def write_uff(frf: FRF, path: str | Path, title: str = "bdft-bench FRF") -> Path:
    """Write ``frf`` as one UFF 58 dataset (ASCII) to ``path``."""
    path = Path(path)
    if path.exists():
        path.unlink()  # pyuff appends to an existing file
    pyuff.UFF(str(path)).write_sets([_dataset(frf, title)], mode="add")
    return path


def frf_to_uff(frf: FRF, title: str = "bdft-bench FRF") -> bytes:
    """The UFF 58 text of ``frf`` (for a download)."""
    fd, tmp = tempfile.mkstemp(suffix=".uff")
    os.close(fd)
    try:
        return write_uff(frf, tmp, title).read_bytes()
    finally:
        os.unlink(tmp)
