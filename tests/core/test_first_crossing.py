"""The first threshold crossing of a simulated pixel on a passing edge (countersink/simulation/first_crossing.py).

The model behind docs/standoff.md "Third round" (benchmarks/edge_profile_tilt.py): each check is a closed form the
numerical model must reproduce, or an ordering the physics fixes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ndtri

from countersink.simulation.dvs import DvsParameters
from countersink.simulation.first_crossing import first_crossing_px

NO_LOWPASS = DvsParameters(cutoff_hz=0.0)
SPEED = 4938.0  # px/s: 0.5 m/s at 90 mm with the default camera (F = 888.9 px)


@pytest.mark.parametrize(("i_from", "i_to"), [(0.5, 0.25), (0.25, 0.5), (0.35, 0.02)])
def test_without_lowpass_the_crossing_is_the_blends_closed_form(i_from, i_to):
    """No low-pass: ``ln(I(s) + dark) - ln(I_from + dark) = +-need`` at
    ``Phi(s/sigma) = q = (I_from + dark)(e^(+-need) - 1) / (I_to - I_from)``, so the event sits ``-sigma Phi^-1(q)``
    ahead of the centre (sigma 0.42 px: the renderer's footprint)."""
    sigma, need, dark = 0.42, 0.2, NO_LOWPASS.dark_level
    sign = math.copysign(1.0, i_to - i_from)
    q = (i_from + dark) * (math.exp(sign * need) - 1.0) / (i_to - i_from)
    got = float(first_crossing_px(i_from, i_to, need, sigma, SPEED, NO_LOWPASS, step_px=0.001))
    assert got == pytest.approx(-sigma * float(ndtri(q)), abs=0.002)


def test_a_sharp_step_lags_by_the_photoreceptors_first_order_response():
    """A sharp step into a dark side: the filtered ``L`` approaches the new level at ``k = 2 pi f_c I_to``, so it has
    moved ``need`` after ``t = -ln(1 - need / |dL|) / k``: the pixel fires ``v t`` past the centre (0.48 px here)."""
    dvs = DvsParameters()
    i_from, i_to, need = 0.35, 0.1, 0.2
    dl = math.log((i_to + dvs.dark_level) / (i_from + dvs.dark_level))
    t = -math.log(1.0 - need / abs(dl)) / (2.0 * math.pi * dvs.cutoff_hz * i_to)
    got = float(first_crossing_px(i_from, i_to, need, 1e-3, SPEED, dvs, step_px=0.001))
    assert got == pytest.approx(-SPEED * t, abs=0.01)
    assert got < -0.4  # the lag dominates: the event trails the edge


def test_a_reference_already_partly_used_fires_earlier_and_a_step_below_need_never():
    """The texture's drift since the pixel's release moves its first crossing: a pixel needing 0.15 of a 0.33 step
    fires ahead of one needing 0.25 (by ~0.2 px at the rim's profile, 20 um at 90 mm); a step below ``need``
    does not fire (NaN)."""
    dvs = DvsParameters()
    d = first_crossing_px(0.5, 0.36, np.array([0.15, 0.2, 0.25, 0.4]), 0.42, SPEED, dvs)
    assert d[0] > d[1] > d[2]
    assert d[0] - d[2] > 0.15
    assert math.isnan(d[3])


def test_slower_edges_lag_less():
    """The low-pass's lag is a time: at a tenth of the speed the event sits farther ahead of the centre."""
    dvs = DvsParameters()
    fast, slow = first_crossing_px(0.5, 0.2, 0.2, 0.42, np.array([SPEED, SPEED / 10]), dvs)
    assert slow > fast


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"i_from": 0.0}, "i_from"),
        ({"need": -0.1}, "need"),
        ({"speed_px_s": math.nan}, "speed_px_s"),
        ({"sigma_px": 0.0}, "sigma_px"),
        ({"step_px": -1.0}, "step_px"),
    ],
)
def test_bad_inputs_are_named(kwargs, name):
    args = {"i_from": 0.5, "i_to": 0.3, "need": 0.2, "sigma_px": 0.42, "speed_px_s": SPEED, "dvs": DvsParameters()}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        first_crossing_px(**args)
