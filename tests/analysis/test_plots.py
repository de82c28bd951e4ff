"""Static figures: files written at the requested size, not blank, clear errors on bad input."""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from gbrom.analysis import plots
from gbrom.analysis.stability import StabilityMap
from gbrom.model.results import SimulationResult

matplotlib = pytest.importorskip("matplotlib")
from matplotlib.image import imread  # noqa: E402

DPI = 50  # small images keep the tests fast; the size check is exact at any dpi


def synthetic_result(kind="FOM", k=80, radius=0.3, phase=0.0, scale=1.0, op="100 krpm, Λ = 25"):
    """A whirling orbit settling from the centre, with forces proportional to the displacement."""
    revolutions = np.linspace(0.0, 4.0, k)
    angle = 2.0 * math.pi * revolutions
    grow = 1.0 - np.exp(-revolutions)
    ecc = np.empty((k, 2, 2))
    for b in range(2):
        r = scale * radius * (1.0 - 0.2 * b) * grow
        ecc[:, b, 0] = 0.1 * grow + r * np.cos(angle + phase)
        ecc[:, b, 1] = r * np.sin(angle + phase)
    force = -40.0 * ecc
    return SimulationResult(
        kind=kind,
        time=angle / 10471.975511965977,
        rotor_position=np.zeros((k, 4)),
        rotor_angle=angle,
        eccentricity=ecc,
        bearing_force=force,
        min_film=np.full((k, 2), 4e-6),
        clearance=4.5e-6,
        speed=np.full(k, 10471.975511965977),
        compressibility_number=np.full(k, 25.0),
        info={"operating_point": op} if op else {},
    )


@pytest.fixture(scope="module")
def three():
    return [
        synthetic_result("FOM"),
        synthetic_result("h-ROM", scale=1.02, phase=0.01),
        synthetic_result("FMU", scale=0.99, phase=-0.01),
    ]


def synthetic_map(n_speeds=4, n_lams=3):
    speeds = np.linspace(6000.0, 20000.0, n_speeds)
    lams = np.linspace(10.0, 50.0, n_lams)
    s, lam = np.meshgrid(speeds, lams, indexing="ij")
    re = -0.1 + 0.12 * (s / 20000.0) * (lam / 50.0)  # unstable only at high speed and Λ
    im = 0.3 + 0.2 * (6000.0 / s)
    leading = re + 1j * im
    return StabilityMap(speeds, lams, leading, re * s, im)


ROWS = [
    {"label": "#1", "error": (0.012, 0.010), "speedup": 35.0, "paper_error": (0.0098, 0.0087), "paper_speedup": 48.0},
    {"label": "#2", "error": (0.004, 0.005), "speedup": 21.0, "paper_error": None, "paper_speedup": None},
    {"label": "40x40", "error": (0.02, 0.019), "speedup": 140.0, "paper_error": (0.015, 0.02), "paper_speedup": 220},
]


def check_png(path, figsize, dpi=DPI):
    assert path.is_file() and path.stat().st_size > 0
    img = imread(path)
    assert img.shape[:2] == (round(figsize[1] * dpi), round(figsize[0] * dpi))
    assert float(np.var(img[..., :3])) > 0.0  # not blank
    # something other than the white background covers a noticeable part of the picture
    assert np.mean(np.any(img[..., :3] < 0.9, axis=-1)) > 0.01


# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [1, 3])
def test_orbits(tmp_path, three, n):
    labels = [f"run {i}" for i in range(n)]
    out = plots.plot_orbits(three[:n], tmp_path / "sub" / "orbits.png", labels=labels, title="orbits", dpi=DPI)
    assert out == tmp_path / "sub" / "orbits.png"
    check_png(out, plots.DEFAULT_FIGSIZE)


def test_orbits_single_result_last_revolutions_and_size(tmp_path):
    big = synthetic_result(radius=0.85)  # reaches the clearance circle
    out = plots.plot_orbits(big, tmp_path / "o.png", last_revolutions=1.5, figsize=(6, 4), dpi=DPI)
    check_png(out, (6, 4))
    out = plots.plot_orbits([big], str(tmp_path / "o2.png"), clearance_circle=False, dpi=DPI)
    check_png(out, plots.DEFAULT_FIGSIZE)


def test_orbit_axes_gravity_down_and_equal_aspect():
    fig = plots._figure((5, 5))
    ax = fig.subplots()
    orbit = synthetic_result().eccentricity[:, 0]
    plots._draw_orbit_axes(ax, 1, [orbit], [plots._style(synthetic_result(), 0)], clearance_circle=True)
    assert ax.yaxis_inverted()  # ε_x (gravity) points down the page
    assert not ax.xaxis_inverted()
    assert ax.get_aspect() == 1.0
    (x0, x1), (y1, y0) = ax.get_xlim(), ax.get_ylim()
    # limits fitted to the data (ε_y horizontal, ε_x vertical) with a margin, not to the unit circle
    assert x0 < orbit[:, 1].min() and x1 > orbit[:, 1].max() and x1 - x0 < 1.0
    assert y0 < orbit[:, 0].min() and y1 > orbit[:, 0].max() and y1 - y0 < 1.0


def test_orbits_bad_input(tmp_path, three):
    with pytest.raises(ValueError, match="empty"):
        plots.plot_orbits([], tmp_path / "x.png")
    with pytest.raises(ValueError, match="labels has 2 entries"):
        plots.plot_orbits(three, tmp_path / "x.png", labels=["a", "b"])
    with pytest.raises(ValueError, match="last_revolutions"):
        plots.plot_orbits(three, tmp_path / "x.png", last_revolutions=0)
    with pytest.raises(ValueError, match="not a SimulationResult"):
        plots.plot_orbits([three[0], "FOM"], tmp_path / "x.png")
    with pytest.raises(ValueError, match="figsize"):
        plots.plot_orbits(three, tmp_path / "x.png", figsize=(0, 5))
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("quantity", ["eccentricity", "force"])
@pytest.mark.parametrize("n", [1, 3])
def test_time_traces(tmp_path, three, quantity, n):
    out = plots.plot_time_traces(three[:n], tmp_path / f"{quantity}.png", quantity=quantity, dpi=DPI)
    check_png(out, plots.DEFAULT_FIGSIZE)


def test_time_traces_bad_input(tmp_path, three):
    with pytest.raises(ValueError, match="quantity must be one of"):
        plots.plot_time_traces(three, tmp_path / "x.png", quantity="pressure")
    with pytest.raises(ValueError, match="empty"):
        plots.plot_time_traces([], tmp_path / "x.png")
    with pytest.raises(ValueError, match="labels"):
        plots.plot_time_traces(three, tmp_path / "x.png", labels=["only one"])


@pytest.mark.parametrize("n", [1, 3])
def test_comparison(tmp_path, three, n):
    others = [synthetic_result(kind, scale=1.0 + 0.01 * (i + 1)) for i, kind in enumerate(["h-ROM", "FMU", "h-ROM"])]
    out = plots.plot_comparison(three[0], others[:n], tmp_path / "cmp.png", labels=list("abc")[:n], dpi=DPI)
    check_png(out, (10.0, 7.0))


def test_comparison_accepts_single_other_and_identical_orbits(tmp_path, three):
    # identical results: zero distance everywhere must not break the log axis
    out = plots.plot_comparison(three[0], three[0], tmp_path / "same.png", dpi=DPI)
    check_png(out, (10.0, 7.0))


def test_comparison_bad_input(tmp_path, three):
    with pytest.raises(ValueError, match="empty"):
        plots.plot_comparison(three[0], [], tmp_path / "x.png")
    with pytest.raises(ValueError, match="labels has 1 entries but others has 2"):
        plots.plot_comparison(three[0], three[1:], tmp_path / "x.png", labels=["a"])
    with pytest.raises(ValueError, match="same times"):
        plots.plot_comparison(three[0], [synthetic_result(k=50)], tmp_path / "x.png")
    shifted = synthetic_result()
    shifted.time = shifted.time + 1e-3
    with pytest.raises(ValueError, match="same times"):
        plots.plot_comparison(three[0], [shifted], tmp_path / "x.png")
    with pytest.raises(ValueError, match="reference"):
        plots.plot_comparison(None, three, tmp_path / "x.png")


@pytest.mark.parametrize(("n_speeds", "n_lams"), [(4, 3), (1, 2), (6, 9)])
@pytest.mark.parametrize("quantity", ["eigenvalue", "growth_rate"])
def test_stability_map(tmp_path, n_speeds, n_lams, quantity):
    smap = synthetic_map(n_speeds, n_lams)
    out = plots.plot_stability_map(smap, tmp_path / "stab.png", title="map", quantity=quantity, dpi=DPI)
    check_png(out, plots.DEFAULT_FIGSIZE)


def test_stability_map_bad_input(tmp_path):
    empty = StabilityMap(np.array([]), np.array([10.0]), np.zeros((0, 1), complex), np.zeros((0, 1)), np.zeros((0, 1)))
    with pytest.raises(ValueError, match="empty"):
        plots.plot_stability_map(empty, tmp_path / "x.png")
    smap = synthetic_map()
    bad = StabilityMap(
        smap.speeds, smap.compressibility_numbers, smap.leading[:, :2], smap.growth_rate, smap.whirl_ratio
    )
    with pytest.raises(ValueError, match="shape"):
        plots.plot_stability_map(bad, tmp_path / "x.png")
    with pytest.raises(ValueError, match="quantity"):
        plots.plot_stability_map(smap, tmp_path / "x.png", quantity="imaginary")


@pytest.mark.parametrize("n", [1, 3])
def test_error_speedup(tmp_path, n):
    out = plots.plot_error_speedup(ROWS[:n], tmp_path / "bars.png", title="table", dpi=DPI)
    check_png(out, plots.DEFAULT_FIGSIZE)


def test_error_speedup_without_paper_values(tmp_path):
    rows = [{"label": f"#{i}", "error": (0.01 * i, 0.0), "speedup": 10.0 * i} for i in range(1, 8)]
    out = plots.plot_error_speedup(rows, tmp_path / "bars.png", dpi=DPI)
    check_png(out, plots.DEFAULT_FIGSIZE)


def test_error_speedup_bad_input(tmp_path):
    with pytest.raises(ValueError, match="empty"):
        plots.plot_error_speedup([], tmp_path / "x.png")
    with pytest.raises(ValueError, match="lacks the key"):
        plots.plot_error_speedup([{"label": "#1", "error": (0.1, 0.1)}], tmp_path / "x.png")
    with pytest.raises(ValueError, match="2 entries"):
        plots.plot_error_speedup([{"label": "#1", "error": (0.1,), "speedup": 3.0}], tmp_path / "x.png")
    with pytest.raises(ValueError, match=">= 0"):
        plots.plot_error_speedup([{"label": "#1", "error": (0.1, -0.1), "speedup": 3.0}], tmp_path / "x.png")
    with pytest.raises(ValueError, match="speedup"):
        plots.plot_error_speedup([{"label": "#1", "error": (0.1, 0.1), "speedup": float("nan")}], tmp_path / "x.png")


def test_real_fom_results_and_map(tmp_path):
    from gbrom.analysis.stability import stability_map
    from gbrom.model.fom import FullOrderModel
    from gbrom.parameters import Grid, OperatingPoint, krpm

    fom = FullOrderModel(grid=Grid(13, 7))
    res = fom.simulate(OperatingPoint(krpm(100), 25), revolutions=2, outputs_per_revolution=20)
    check_png(plots.plot_orbits(res, tmp_path / "o.png", dpi=DPI), plots.DEFAULT_FIGSIZE)
    check_png(plots.plot_time_traces(res, tmp_path / "t.png", quantity="force", dpi=DPI), plots.DEFAULT_FIGSIZE)
    check_png(plots.plot_comparison(res, res, tmp_path / "c.png", dpi=DPI), (10.0, 7.0))
    smap = stability_map(fom, [krpm(60), krpm(140)], [10.0, 50.0])
    check_png(plots.plot_stability_map(smap, tmp_path / "s.png", dpi=DPI), plots.DEFAULT_FIGSIZE)


def test_matplotlib_is_imported_lazily_and_no_global_backend_change(tmp_path):
    code = textwrap.dedent(
        f"""
        import sys
        import gbrom.analysis.plots as plots
        assert "matplotlib" not in sys.modules, "importing the module must not import matplotlib"
        import matplotlib
        # read the raw setting: matplotlib.get_backend() would itself import pyplot and resolve the backend
        backend = dict.__getitem__(matplotlib.rcParams, "backend")
        sys.path.insert(0, {str(__file__.rsplit("/", 1)[0])!r})
        from test_plots import synthetic_result
        plots.plot_orbits(synthetic_result(), {str(tmp_path / "lazy.png")!r}, dpi=30)
        assert "matplotlib.pyplot" not in sys.modules, "pyplot must not be used"
        assert dict.__getitem__(matplotlib.rcParams, "backend") is backend
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "lazy.png").stat().st_size > 0
