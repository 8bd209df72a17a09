"""The plots write valid, non-blank PNGs with each group in its own colour."""

from __future__ import annotations

import numpy as np
import pytest
from imitation.data.types import TrajectoryWithRew

pytest.importorskip("matplotlib")

from matplotlib import colors as mcolors  # noqa: E402
from matplotlib import image as mimage  # noqa: E402

from s3rr_gym import CurveConfig, DegradationDataset, DegradedTrajectory  # noqa: E402
from s3rr_gym.errors import EvaluationError  # noqa: E402
from s3rr_gym.evaluation import plots  # noqa: E402
from s3rr_gym.phase2.curve import fit_sigmoid  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def traj(total: float, length: int = 20) -> TrajectoryWithRew:
    rews = np.full(length, total / length, np.float32)
    return TrajectoryWithRew(obs=np.zeros((length + 1, 3), np.float32), acts=np.zeros((length, 1), np.float32),
                             infos=None, terminal=True, rews=rews)


def noisy_return(seed: int):
    """A 'learned reward': the true return times 0.01 plus noise (so r is high, not 1)."""
    rng = np.random.default_rng(seed)
    return lambda t: 0.01 * float(np.sum(t.rews)) + float(rng.normal(0.0, 1.0))


def dataset(levels=(0.0, 0.25, 0.5, 0.75, 1.0), per_level: int = 4) -> DegradationDataset:
    rng = np.random.default_rng(1)
    items = []
    for eta in levels:
        for _ in range(per_level):
            true = 1000.0 * (1.0 - eta) + rng.normal(0, 60)
            ref = 50.0 / (1.0 + np.exp(8.0 * (eta - 0.5))) + rng.normal(0, 2)
            items.append(DegradedTrajectory(eta=eta, trajectory=traj(true), reference_return=float(ref)))
    return DegradationDataset(items)


def read_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 5_000  # a real figure, not an empty canvas
    img = mimage.imread(str(path))
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    rgb = img[..., :3]
    assert rgb.std() > 0.05  # not blank
    return rgb


def pixels_near(rgb: np.ndarray, color: str, alpha: float = 1.0, tol: float = 0.08) -> int:
    """Pixels within ``tol`` of ``color`` drawn at ``alpha`` over white."""
    target = alpha * np.array(mcolors.to_rgb(color)) + (1.0 - alpha)
    return int(np.sum(np.all(np.abs(rgb - target) < tol, axis=-1)))


def test_scatter_writes_png_with_each_group_in_its_colour(tmp_path):
    ds = dataset()
    demos = [traj(v) for v in (700.0, 800.0, 900.0, 1250.0)]
    held = [traj(v) for v in (-2000.0, -300.0, 0.0, 1500.0, 3000.0)]
    out = plots.plot_return_scatter(noisy_return(0), tmp_path / "sub" / "fig2.png", demos=demos, dataset=ds,
                                    held_out=held, title="test")
    assert out == tmp_path / "sub" / "fig2.png"
    rgb = read_png(out)
    for color in (plots.DEMO_COLOR, plots.DATASET_COLOR, plots.HELD_OUT_COLOR):
        assert pixels_near(rgb, color, plots.SCATTER_ALPHA) > 30, color


def test_scatter_without_held_out_has_no_held_out_colour(tmp_path):
    out = plots.plot_return_scatter(noisy_return(0), tmp_path / "fig2.png", demos=[traj(1.0), traj(5.0)],
                                    dataset=dataset())
    rgb = read_png(out)
    assert pixels_near(rgb, plots.DEMO_COLOR, plots.SCATTER_ALPHA) > 30
    assert pixels_near(rgb, plots.HELD_OUT_COLOR, plots.SCATTER_ALPHA) == 0


def test_scatter_errors(tmp_path):
    with pytest.raises(EvaluationError, match="at least one"):
        plots.plot_return_scatter(noisy_return(0), tmp_path / "a.png")
    with pytest.raises(EvaluationError, match="png"):
        plots.plot_return_scatter(noisy_return(0), tmp_path / "a.jpg", held_out=[traj(1.0), traj(2.0)])
    with pytest.raises(EvaluationError, match="at least 2"):
        plots.plot_return_scatter(noisy_return(0), tmp_path / "a.png", held_out=[traj(1.0)])


def test_degradation_curve_writes_png(tmp_path):
    ds = dataset()
    levels, means = ds.level_means("reference")
    curve = fit_sigmoid(levels, means, CurveConfig())
    assert not curve.degenerate
    out = plots.plot_degradation_curve(ds, curve, tmp_path / "curve.png", title="noise")
    rgb = read_png(out)
    assert pixels_near(rgb, plots.REFERENCE_COLOR) > 30
    assert pixels_near(rgb, plots.TRUE_COLOR) > 30


def test_degradation_curve_with_fallback_curve(tmp_path):
    ds = dataset(levels=(0.0, 1.0))  # two levels: the fit falls back to interpolation
    levels, means = ds.level_means("reference")
    curve = fit_sigmoid(levels, means, CurveConfig())
    assert curve.fallback
    read_png(plots.plot_degradation_curve(ds, curve, tmp_path / "curve.png"))
    with pytest.raises(EvaluationError, match="non-empty"):
        plots.plot_degradation_curve(DegradationDataset([]), curve, tmp_path / "empty.png")
