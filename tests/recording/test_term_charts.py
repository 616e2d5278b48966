"""The non-geometric terms' tab of a run's recording, read back: residuals against a
term's covariate before and after, with each leg's fitted slope, and the coefficients."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.recording import Recorder
from bench.recording.chart import Axis, Chart
from bench.recording.readback import layout_problems, shown_entities
from bench.recording.terms import TermView, log_terms
from tests.rrd_read import rrd_column

# The chart canvas (bench.recording.chart): 160 x 80 units.
WIDTH, HEIGHT = 160.0, 80.0


@pytest.fixture(scope="module")
def terms_rrd(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    rng = np.random.default_rng(7)
    n = 40
    forces = -rng.uniform(50.0, 600.0, (n, 6))  # [N] compression
    c = np.array([2.0, 4.0, 6.0, 3.0, 5.0, 1.0]) * 1e-8  # [m/N]
    noise = rng.normal(0.0, 1e-6, (n, 6))
    before = noise + c * forces  # the geometry alone cannot follow the forces
    after = noise
    path = tmp_path_factory.mktemp("terms") / "run.rrd"
    with Recorder(path) as rec:
        rec.log_residuals(0, after)
        view = TermView("compliance", forces, c, c * 1.01)
        log_terms(rec, [view], before, after)
        rec.close()
    return path, {"forces": forces, "c": c, "before": before, "after": after}


def _slope(path: Path, entity: str, leg: int, x_axis: Axis, y_axis: Axis) -> float:
    """The fitted line of `leg` (0-based) in data units per unit, from its canvas strip."""
    lines = rrd_column(path, f"{entity}/lines", "LineStrips2D:strips")[0]
    (a, b) = np.array(lines[leg])
    x = [x_axis.lo + (x_axis.hi - x_axis.lo) * v[0] / WIDTH for v in (a, b)]
    y = [y_axis.lo + (y_axis.hi - y_axis.lo) * (1 - v[1] / HEIGHT) for v in (a, b)]
    return float((y[1] - y[0]) / (x[1] - x[0]))


def test_the_residuals_follow_the_leg_force_before_and_not_after(
    terms_rrd: tuple[Path, dict[str, np.ndarray]],
) -> None:
    path, data = terms_rrd
    f, c = data["forces"], data["c"]
    for when, slope in (("before", c * 1e6), ("after", np.zeros(6))):
        entity = f"/charts/terms_compliance_{when}"
        r_um = data[when] * 1e6
        x_axis, y_axis = Axis.fit("f", f), Axis.fit("r", r_um, zero=True)
        pts = np.array(rrd_column(path, f"{entity}/markers", "Points2D:positions")[0])
        assert pts.shape == (40 * 6, 2)
        expected = Chart(x_axis, y_axis, []).canvas(f.T.ravel(), r_um.T.ravel())
        assert np.allclose(pts, expected, atol=1e-3)
        for leg in range(6):
            # Fitted over 40 poses with 1 um noise across ~550 N: slope std ~3e-3 um/N.
            assert _slope(path, entity, leg, x_axis, y_axis) == pytest.approx(
                slope[leg], abs=0.02
            ), (when, leg)


def test_the_terms_tab_shows_every_chart(terms_rrd: tuple[Path, dict[str, np.ndarray]]) -> None:
    path, data = terms_rrd
    assert layout_problems(path) == []
    shown = shown_entities(path)
    titles = [t for t in shown if "leg force" in t or "compliance per leg" in t]
    assert len(titles) == 3, list(shown)
    assert all(shown[t] for t in titles)
    # The coefficients: hidden and identified, per leg, in um/kN.
    entity = "/charts/terms_compliance_coefficients"
    pts = np.array(rrd_column(path, f"{entity}/markers", "Points2D:positions")[0])
    values = np.concatenate([data["c"], 1.01 * data["c"]]) * 1e9
    y_axis = Axis.fit("c", values, zero=True)
    legs = np.tile(np.arange(1.0, 7.0), 2)
    expected = Chart(Axis("leg", 0.5, 6.5), y_axis, []).canvas(legs, values)
    assert np.allclose(pts, expected, atol=1e-3)
