"""Thesis-like matplotlib figures: PNGs are produced, small, and not blank."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_mj.viz.figures import LAYOUTS, experiment_figure


def _ink(path) -> tuple[float, int]:
    """Fraction of non-white pixels and number of distinct colours of a PNG."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path)[..., :3]
    ink = np.mean(np.any(img < 0.95, axis=-1))
    colours = len(np.unique((img.reshape(-1, 3) * 255).astype(np.uint8), axis=0))
    return float(ink), colours


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_png_written_and_not_blank(switching_run, tmp_path, layout):
    traj = switching_run.trajectory
    path = experiment_figure([("run A", traj), ("run B", traj)], layout, tmp_path / f"{layout}.png",
                             title=f"layout {layout}")
    assert path.is_file()
    assert 10_000 < path.stat().st_size < 150_000
    ink, colours = _ink(path)
    assert ink > 0.03, f"figure looks blank ({ink:.3%} ink)"
    assert colours > 20


def test_blank_input_is_rejected(switching_run, tmp_path):
    with pytest.raises(ValueError, match="layout"):
        experiment_figure([("a", switching_run.trajectory)], "nope", tmp_path / "x.png")
    with pytest.raises(ValueError, match="no runs"):
        experiment_figure([], "full", tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()
