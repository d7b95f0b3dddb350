"""The learning-curve figure every seed run carries: its TD-loss axis is labelled."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from studies.worker import learning_curve_figure


def _labelled_ticks(curve: pd.DataFrame) -> list[float]:
    """The loss axis's tick values inside the data range that carry a printed label."""
    fig = learning_curve_figure(curve, "seed 0")
    fig.canvas.draw()  # formatters decide their labels at draw time
    axis = fig.axes[1]
    low, high = axis.get_ylim()
    ticks = [*axis.yaxis.get_major_ticks(), *axis.yaxis.get_minor_ticks()]
    return sorted(
        float(t.get_loc())
        for t in ticks
        if t.label1.get_visible() and t.label1.get_text().strip() and low <= t.get_loc() <= high
    )


def _curve(loss: np.ndarray) -> pd.DataFrame:
    episodes = np.arange(1, len(loss) + 1)
    return pd.DataFrame({"episode": episodes, "return": -episodes * 0.1, "mean_loss": loss})


@pytest.mark.parametrize(
    "loss",
    [
        np.linspace(2000.0, 1300.0, 400),  # within a decade (a symlog axis labelled nothing)
        np.geomspace(5e4, 3.0, 400),  # falling by four decades
        np.linspace(0.0, 50.0, 400),  # starts at zero (no log axis possible)
    ],
    ids=["flat", "decades", "from-zero"],
)
def test_the_td_loss_axis_has_at_least_three_labelled_ticks(loss: np.ndarray) -> None:
    assert len(_labelled_ticks(_curve(loss))) >= 3
