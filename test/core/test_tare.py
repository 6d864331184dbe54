"""The tare window: mean of the last samples, only at rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfsea_core import ParameterError, RfseaError
from rfsea_core.tare import TareWindow


def test_bias_is_the_mean_of_the_last_window(rng=np.random.default_rng(5)):
    window = TareWindow(100, max_std=0.5)
    for v in rng.normal(-3.0, 0.2, 500):
        window.add(float(v))
    values = list(window._values)
    assert len(values) == 100
    assert window.bias() == pytest.approx(math.fsum(values) / 100, rel=1e-15)


def test_an_unfilled_window_is_refused():
    window = TareWindow(10, max_std=0.5)
    for v in range(9):
        window.add(1.0)
    with pytest.raises(RfseaError, match="only 9 of 10 samples"):
        window.bias()


def test_a_moving_estimate_is_refused_with_its_spread():
    window = TareWindow(100, max_std=0.5)
    for t in np.linspace(0, 1, 100):
        window.add(float(10 * np.sin(2 * np.pi * t)))
    with pytest.raises(RfseaError, match="not at rest: the estimate varied by 7.0"):
        window.bias()
    window.clear()
    with pytest.raises(RfseaError, match="only 0 of 100"):
        window.bias()


@pytest.mark.parametrize(
    "samples, std, name",
    [
        (1, 0.5, "tare_window"),
        (2.5, 0.5, "tare_window"),
        (10, 0.0, "tare_max_std"),
        (10, math.nan, "tare_max_std"),
    ],
)
def test_bad_settings_are_refused_by_name(samples, std, name):
    with pytest.raises(ParameterError, match=name):
        TareWindow(samples, std)
