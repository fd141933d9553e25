"""The wearer's hip height (WalkingPattern.height_harmonics): the built motion's back frame, by
Pinocchio's kinematics of its configuration, sampled over one step at the gait's pace and
analysed with numpy's FFT -- not with the builder's formulas.

- The hip's vertical acceleration at the issue's target pace (100 steps/min x 0.6 m) stays
  within +-0.3 g with the default (K = 2; measured +-0.24 g, about the +-0.2 g of the wearer's
  ground reaction); the clinical profile (K = 0) asks for more than g downward, which no
  ground can give (the check can fail).
- The default's height is the clinical profile's mean and first two harmonics: its higher
  harmonics vanish and its first two equal the clinical profile's.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from exo_pin.exceptions import ParameterError
from exo_pin.human import WalkingMotion, WalkingPattern
from exo_pin.walk import WalkParameters

G = 9.81
TARGET = WalkingPattern(steps=6, cadence=100.0, step_length=0.6)


def _back_height(exo, walk: WalkingMotion, times: np.ndarray) -> np.ndarray:
    """The back frame's height [m] at ``times`` from the motion's configuration (grid samples)."""
    model, data = exo.model, exo.data
    fid = exo.frame_id("back")
    idx = np.rint(np.asarray(times) / walk.spacing).astype(int)
    out = np.empty(len(idx))
    for j, i in enumerate(idx):
        pin.framesForwardKinematics(model, data, walk.q[i])
        out[j] = data.oMf[fid].translation[1]
    return out


@pytest.fixture(scope="module")
def target_walks(exo):
    """The target pace's unilateral walk (standing start, its start ramp), K = 2 and K = 0."""
    pattern = WalkParameters(pattern=TARGET).pattern
    assert pattern.height_harmonics == 2
    return {k: WalkingMotion.build(exo, replace(pattern, height_harmonics=k), dt=1e-4) for k in (2, 0)}


def test_hip_vertical_acceleration_stays_within_what_the_ground_can_give(exo, target_walks):
    """Second difference of the back's height over 1 ms steps, the whole walk: K = 2 within
    +-0.3 g; the clinical profile beyond -g (the ground would have to pull)."""
    h = 1e-3
    lows = {}
    for k, walk in target_walks.items():
        t = np.arange(h, walk.t_end - h, h)
        y = _back_height(exo, walk, t)
        a = (y[2:] - 2.0 * y[1:-1] + y[:-2]) / h**2
        lows[k] = (float(a.min()), float(a.max()))
    lo, hi = lows[2]
    assert -0.3 * G < lo and hi < 0.3 * G, f"K = 2: the hip accelerates at {lo:.2f} .. {hi:.2f} m/s^2"
    assert lows[0][0] < -G, f"the clinical profile's lowest acceleration {lows[0][0]:.2f} m/s^2 (test data)"


def test_hip_height_is_the_clinical_profile_first_two_harmonics(exo, target_walks):
    """One step at pace, 512 samples: the default's harmonics 3..39 vanish and its harmonics 1
    and 2 equal the clinical profile's, each to 1e-4 of the first (measured 2e-5 and 1e-5: the
    grid rounds the sample times to 0.05 ms); the clinical profile's third is 0.7 of its first
    (the pelvis drops differ by a constant, which only the mean sees)."""
    step = 60.0 / TARGET.cadence
    spectra = {}
    for k, walk in target_walks.items():
        t0 = walk.pattern.start_ramp + 0.1  # at pace: after the start ramp
        assert t0 + step < walk.t_end - step
        t = t0 + np.arange(512) * (step / 512)
        spectra[k] = np.fft.rfft(_back_height(exo, walk, t)) / 512
    filt, clin = spectra[2], spectra[0]
    first = abs(filt[1])
    assert first > 1e-3, f"test data: a first harmonic of {first:.3g} m"
    assert np.abs(filt[3:40]).max() < 1e-4 * first, np.abs(filt[3:8]) / first
    assert np.abs(clin[3:8]).max() > 2e-2 * first, "the clinical profile has higher harmonics (test data)"
    assert np.allclose(filt[1:3], clin[1:3], rtol=0, atol=1e-4 * first), (filt[1:3], clin[1:3])


def test_height_harmonics_is_checked():
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(
            ParameterError, match=r"WalkingPattern.height_harmonics: expected an integer >= 0"
        ):
            WalkingPattern(height_harmonics=bad)
    assert WalkingPattern(height_harmonics=0).height_harmonics == 0
