"""The tare window: mean of the last samples, only at rest."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from rfsea_core import ParameterError, RfseaError
from rfsea_core.tare import TareRefused, TareWindow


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


def filled(mean: float, samples: int = 50, spread: float = 0.1) -> TareWindow:
    """A window at rest: ``mean`` +- ``spread`` alternately (its mean is exactly ``mean``)."""
    window = TareWindow(samples, max_std=0.5)
    for k in range(samples):
        window.add(mean + (spread if k % 2 else -spread))
    return window


@pytest.mark.parametrize("mean", [4.9, -4.9, 0.0])
def test_a_bias_within_the_limit_is_the_window_mean(mean):
    assert filled(mean).tare(5.0) == pytest.approx(mean, abs=1e-12)


@pytest.mark.parametrize("mean", [5.1, -30.0])
def test_a_bias_beyond_the_limit_is_refused_naming_both_unless_forced(mean):
    window = filled(mean)
    expected = re.escape(f"bias would be {mean:+.3f} N, beyond the limit of 5 N")
    with pytest.raises(TareRefused, match=expected) as refused:
        window.tare(5.0)
    assert refused.value.bias_n == pytest.approx(mean) and refused.value.limit_n == 5.0
    assert window.tare(5.0, force=True) == pytest.approx(mean, abs=1e-12)


def test_the_limit_applies_to_the_new_bias_with_the_previous_one():
    # estimates that already have 3 N subtracted read 3 N more: the new bias is 6 N
    window = filled(3.0)
    with pytest.raises(TareRefused, match=r"\+6.000 N"):
        window.tare(5.0, previous_bias_n=3.0)
    # a bias of 4 N with 3 N already subtracted: the estimates read -1 N over a second tare
    assert filled(-1.0).tare(5.0, previous_bias_n=4.0) == pytest.approx(3.0, abs=1e-12)


def test_forcing_does_not_tare_a_window_in_motion_or_unfilled():
    window = TareWindow(100, max_std=0.5)
    for t in np.linspace(0, 1, 100):
        window.add(float(20 + 10 * np.sin(2 * np.pi * t)))
    with pytest.raises(RfseaError, match="not at rest"):
        window.tare(5.0, force=True)
    window.clear()
    with pytest.raises(RfseaError, match="only 0 of 100"):
        window.tare(5.0, force=True)


@pytest.mark.parametrize("limit", [0.0, -1.0, math.inf, math.nan])
def test_a_bad_limit_is_refused_by_name(limit):
    with pytest.raises(ParameterError, match="tare_max_bias_n"):
        filled(0.0).tare(limit)
