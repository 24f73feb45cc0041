"""Shared helpers: synthetic linear systems with exactly known FRFs, shorter test frames."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from protocols.definition import TestDefinition

FS_HZ = 512.0


def short_frames(d: TestDefinition, seconds: float = 5.0) -> TestDefinition:
    """The same test with records and every control frame ``seconds`` long: it converges and
    reaches acquisition in fewer rig seconds (what the test checks does not depend on them)."""
    doc = d.model_dump()
    doc["acquisition"]["record_s"] = seconds
    for part in (doc, doc["second"] or {}):
        if "control" in part:
            part["control"]["frame_s"] = seconds
    return TestDefinition.model_validate(doc)


def second_order_ba(f0_hz: float = 3.0, zeta: float = 0.2, fs_hz: float = FS_HZ):
    """Bilinear discretisation of ω²/(s² + 2ζωs + ω²) as (b, a); its freqz is the exact FRF."""
    w0 = 2 * np.pi * f0_hz
    wd = w0 * np.sqrt(1 - zeta**2)
    poles = [complex(-zeta * w0, wd), complex(-zeta * w0, -wd)]
    z, p, k = signal.bilinear_zpk([], poles, w0**2, fs=fs_hz)
    b, a = signal.zpk2tf(z, p, k)
    return np.real(b), np.real(a)


def exact_response(b, a, freq_hz, fs_hz: float = FS_HZ):
    return signal.freqz(b, a, worN=np.asarray(freq_hz), fs=fs_hz)[1]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
