"""The figures: written, legends in a fixed order beside the axes, noisy estimates clipped."""

from __future__ import annotations

import re

import numpy as np
import pytest

import rfsea_core
from rfsea_core.evaluation import LABELS
from rfsea_ros.cli import plots

#: The RMS figure at the end of a legend entry.
RMS = re.compile(r" \((clipped, )?RMS [^)]*\)$")


@pytest.fixture
def saved(monkeypatch):
    """The figures handed to ``_save``, kept open for inspection."""
    figures = []
    original = plots._save

    def keep(fig, path):
        figures.append(fig)
        return original(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    monkeypatch.setattr("matplotlib.pyplot.close", lambda fig=None: None)
    yield figures
    monkeypatch.undo()
    import matplotlib.pyplot as plt

    for fig in figures:
        plt.close(fig)


def _run(rng: np.random.Generator, kalman_first: bool):
    times = np.arange(0, 1.0, 1e-3)
    truth = 50 * np.sin(2 * np.pi * times)
    estimates = {
        "spring": truth + 20 * np.sin(16 * np.pi * times),
        "lfo": truth + rng.normal(0, 5, times.size),
        "kalman_thesis": truth + rng.normal(0, 60, times.size),  # far beyond the truth's range
        "kalman": truth + 0.01,
        "smoother": truth - 0.01,
    }
    if kalman_first:  # a different dict order must not change the legends
        estimates = {
            k: estimates[k] for k in ("kalman", "kalman_thesis", "smoother", "lfo", "spring")
        }
    rms = {k: float(np.sqrt(np.mean((v - truth) ** 2))) for k, v in estimates.items()}
    return times, truth, estimates, rms


def test_estimation_figure_legends_limits_and_order(tmp_path, saved):
    rng = np.random.default_rng(0)
    legends = []
    for kalman_first in (False, True):
        times, truth, estimates, rms = _run(rng, kalman_first)
        path = plots.estimation_figure(
            times, truth, estimates, rms, "test", tmp_path / f"est_{kalman_first}.png"
        )
        assert path.stat().st_size > 0
        fig = saved[-1]
        top, middle, error = fig.axes[:3]
        texts = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in (top, middle, error)]
        legends.append([[RMS.sub("", t) for t in panel] for panel in texts])
        # every legend outside the axes, to the right
        fig.canvas.draw()
        for ax in (top, middle, error):
            assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1
        # the noisy estimate is clipped and says so; the truth's range is inside the limits
        assert any("clipped, RMS" in t for t in texts[1])
        low, high = middle.get_ylim()
        assert low < truth.min() and truth.max() < high
        assert high < estimates["kalman_thesis"].max()
        assert not any("clipped" in t for t in texts[0])
        # the error axis from the data after start-up, not from its spikes or to 1e3
        e_low, e_high = error.get_ylim()
        assert 1e-4 <= e_low < 0.01 and 60 < e_high < 400
    assert legends[0] == legends[1]
    assert legends[0][0] == ["true external force"] + [
        LABELS[k] for k in ("spring", "kalman", "smoother")
    ]
    assert legends[0][2] == [
        LABELS[k] for k in ("spring", "lfo", "kalman_thesis", "kalman", "smoother")
    ]


def test_model_figures(tmp_path, saved):
    params = rfsea_core.ActuatorParams()
    assert plots.bode_figure(params, tmp_path / "bode.png").stat().st_size > 0
    bode = saved[-1]
    assert len(bode.legends) == 1 and all(ax.get_legend() is None for ax in bode.axes)
    assert plots.pole_zero_figure(params, tmp_path / "pz.png").stat().st_size > 0
    ax = saved[-1].axes[0]
    assert "$" in ax.get_title()
    notes = [t.get_text() for t in ax.texts]
    assert any(note.startswith("s = 0:") for note in notes)
