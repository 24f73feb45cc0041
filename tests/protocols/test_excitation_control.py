"""Random synthesis and the closed-loop control law, on synthetic plants."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from analysis.frf import estimate
from protocols.control import RandomController
from protocols.definition import Control, Excitation, load_definition
from protocols.random_synth import RandomSynth

FS = 512.0


def test_synth_is_continuous_with_the_wanted_psd_and_crest():
    synth = RandomSynth(FS, 10.0, (0.5, 7.5), 3.5, np.random.default_rng(1))
    psd = np.where(synth.freq_hz < 3.0, 0.02, 0.005)
    synth.set_psd(psd)
    x = np.concatenate([synth.take(n) for n in [17, 5000, 333] * 60])
    frf_like = estimate(x, x, FS)  # gxx is the stream's PSD on the band's lines
    inside = (frf_like.freq_hz > 0.7) & (frf_like.freq_hz < 7.3)
    want = np.interp(frf_like.freq_hz, synth.freq_hz, psd)
    ratio_db = 10 * np.log10(frf_like.gxx / want)
    low, high = frf_like.freq_hz < 2.8, frf_like.freq_hz > 3.2
    assert abs(np.mean(ratio_db[inside & low])) < 0.5
    assert abs(np.mean(ratio_db[inside & high])) < 0.5
    # no jump anywhere: the largest sample-to-sample step is that of a 7.5 Hz signal
    assert np.max(np.abs(np.diff(x))) < 2 * np.pi * 7.5 / FS * 4 * np.std(x)
    assert np.max(np.abs(x)) / np.std(x) < 4.2  # crest limited near 3.5 (overlap-add adds a bit)
    out_of_band = estimate(x, x, FS, band_hz=(10.0, 50.0)).gxx
    assert np.max(out_of_band) < 1e-6 * np.max(psd)
    with pytest.raises(ValueError, match="one value per line"):
        synth.set_psd(np.ones(3))


def _run_loop(plant_ba, exc: Excitation, ctl: Control, frames: int, change_at: int | None = None):
    rng = np.random.default_rng(5)
    synth = RandomSynth(FS, ctl.frame_s, exc.band_hz, exc.crest_factor, rng)
    c = RandomController(FS, synth.freq_hz, exc, ctl, drive_rms_limit=100.0)
    b, a = plant_ba
    zi = np.zeros(max(len(a), len(b)) - 1)
    history = []
    for i in range(frames):
        synth.set_psd(c.drive_psd)
        d = synth.take(int(ctl.frame_s * FS))
        gain = 4.0 if (change_at is not None and i >= change_at) else 1.0
        y, zi = signal.lfilter(b, a, d, zi=zi)
        history.append(c.frame_done(d, gain * y + 1e-4 * rng.standard_normal(d.size)))
    return history


def test_control_converges_within_8_frames_and_holds():
    definition = load_definition("fdft")
    b, a = signal.butter(2, 3.0, fs=FS)  # a plant that falls by 30 dB across the band
    hist = _run_loop((b * 15.0, a), definition.excitation, definition.control, 16)
    first_full = next(i for i, s in enumerate(hist) if s.level_db == 0.0)
    converged = next(i for i, s in enumerate(hist) if s.converged)
    assert converged - first_full < 8
    assert all(s.max_error_db <= 1.5 for s in hist[converged:])
    assert hist[0].level_db == -12.0 and not hist[0].abort


def test_control_flags_a_plant_that_changes_beyond_the_abort_band():
    definition = load_definition("cd")
    b, a = signal.butter(2, 5.0, fs=FS)
    hist = _run_loop((b * 20.0, a), definition.excitation, definition.control, 14, change_at=10)
    converged = next(i for i, s in enumerate(hist) if s.converged)
    assert converged < 10 and not any(s.abort for s in hist[converged:10])
    assert hist[10].abort and hist[10].max_error_db > definition.control.abort_db


def test_washout_states_follow_the_exact_recursion_across_chunks():
    """The platform's washout in blocks of any length (a cached product per 64 samples) gives
    the states of ``x[i+1] = Φ x[i] + Γ a[i]`` stepped sample by sample, and its commanded
    acceleration is the second derivative of those states' heave."""
    from protocols.actuators import _Washout

    washout = _Washout(FS)
    rng = np.random.default_rng(4)
    x = np.zeros(2)
    for n in [205, 51, 1, 0, 64, 65, 130, 51]:
        accel = 3.0 * rng.standard_normal(n)
        exact = np.empty((n, 2))
        for i in range(n):
            exact[i] = x
            x = washout.phi @ x + washout.gam * accel[i]
        z, v, a_cmd = washout.run(accel)
        assert np.allclose(np.c_[z, v], exact, rtol=0, atol=1e-12)
        assert np.allclose(a_cmd, accel + washout.a[1] @ exact.T, rtol=0, atol=1e-9)
    assert np.allclose(washout.x, x, rtol=0, atol=1e-12)
