"""`onepedal plot` and onepedal.plots.plot_runs: the figure files exist and show each run's data.

Named checks:
- every panel's line of each run carries that run's trace (speed in km/h, the force, the slips, the
  torques, the battery energy integrated by the trapezoid rule);
- the PNG the command writes is the figure plot_runs draws (same pixels), its size is the figure's,
  and every panel holds pixels of each run's colour, none of a colour no run has;
- bad input (unknown panel, a metrics-only run, a missing directory, an unknown format) exits 2 and
  writes nothing.
"""
from __future__ import annotations

import numpy as np
import pytest

import onepedal
from onepedal.cli import EXIT_BAD_INPUT, EXIT_OK, main
from onepedal.plots import KMH, PLOT_WHAT, RUN_COLORS, plot_runs

SHORT = {"sim.t_end": 30.0}


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    a, b = d / "fcts", d / "fc"
    assert main(["run", "paper-speed", "-q", "--set", "sim.t_end=30", "--out", str(a)]) == EXIT_OK
    assert main(["run", "paper-speed", "--controller", "fc", "-q", "--set", "sim.t_end=30", "--out", str(b)]) == EXIT_OK
    return a, b


def _lines(ax, color):
    import matplotlib.colors as mc

    return [ln for ln in ax.get_lines() if mc.to_hex(ln.get_color()) == color]


def test_every_panel_carries_each_runs_trace(run_dirs):
    runs = [onepedal.load_result(d) for d in run_dirs]
    fig = plot_runs(runs, what=list(PLOT_WHAT))
    panels = ["tracking", "error", "friction", "slip", "torque", "energy"]
    assert len(fig.axes) == len(panels)
    ax = dict(zip(panels, fig.axes))
    for i, r in enumerate(runs):
        tr, col = r.trace, RUN_COLORS[i]

        def ys(name):
            return [np.asarray(ln.get_ydata(), dtype=float) for ln in _lines(ax[name], col)]

        def has(name, want):
            assert any(y.shape == want.shape and np.allclose(y, want, rtol=0, atol=1e-9) for y in ys(name)), (name, i)

        has("tracking", tr["v"] * KMH)
        has("tracking", tr["v_ref"] * KMH)
        has("error", tr["error"] * KMH)
        has("friction", tr["Fx_f"])
        has("friction", tr["mu_road"] * tr["Fz_f"])
        has("friction", -tr["mu_road"] * tr["Fz_f"])
        has("slip", tr["slip_f"])
        has("slip", tr["slip_r"])
        has("torque", tr["torque"])
        has("torque", tr["torque_request"])
        energy = np.concatenate([[0.0], np.cumsum(0.5 * (tr["P_batt"][1:] + tr["P_batt"][:-1]) * np.diff(tr["t"]))])
        has("energy", energy / 3.6e3)
        for ln in _lines(ax["tracking"], col):
            assert np.array_equal(ln.get_xdata(), tr["t"])
    # FCTS has a force bound, FC none (its Fx_max is NaN): only FCTS draws +-F_max
    assert any(np.allclose(y, runs[0].trace["Fx_max"]) for y in
               [np.asarray(ln.get_ydata(), float) for ln in _lines(ax["friction"], RUN_COLORS[0])])
    assert not np.isfinite(runs[1].trace["Fx_max"]).any()
    assert len(_lines(ax["friction"], RUN_COLORS[1])) == 3
    # the legend names the runs
    assert [t.get_text() for t in ax["tracking"].get_legend().get_texts()] == ["paper-speed [fcts]", "paper-speed [fc]"]


def _rgb(hex_color):
    return np.array([int(hex_color[k:k + 2], 16) for k in (1, 3, 5)], dtype=float) / 255.0


def _count(img, box, color, tol=0.06):
    x0, y0, x1, y1 = box
    sub = img[y0:y1, x0:x1, :3]
    return int(np.sum(np.all(np.abs(sub - _rgb(color)) < tol, axis=-1)))


def test_the_png_shows_each_run_in_every_panel(run_dirs, tmp_path):
    import matplotlib.image as mpimg

    what = ["tracking", "friction", "slip", "torque", "energy"]
    out = tmp_path / "cmp.png"
    assert main(["plot", *map(str, run_dirs), "--what", ",".join(what), "--out", str(out), "-q"]) == EXIT_OK
    assert out.is_file() and out.stat().st_size > 20_000
    img = mpimg.imread(out)
    fig = plot_runs(list(run_dirs), what, path=tmp_path / "api.png")
    ref = mpimg.imread(tmp_path / "api.png")
    assert img.shape == ref.shape and np.array_equal(img, ref)  # the command draws what the API draws
    dpi = 150  # savefig.dpi of onepedal's figures
    h, w = img.shape[:2]
    assert (w, h) == (round(fig.get_figwidth() * dpi), round(fig.get_figheight() * dpi))
    assert len(fig.axes) == 6
    for k, ax in enumerate(fig.axes):
        p = ax.get_position()
        box = (int(p.x0 * w), int((1 - p.y1) * h), int(p.x1 * w), int((1 - p.y0) * h))
        for i in range(2):
            assert _count(img, box, RUN_COLORS[i]) > 200, (k, i)  # each run's line is drawn in the panel
        assert _count(img, box, RUN_COLORS[2]) == 0, k  # no third run: its colour is nowhere


def test_one_run_dir_defaults_to_plot_png_inside_it(run_dirs, capsys):
    a = run_dirs[0]
    assert main(["plot", str(a), "--what", "tracking"]) == EXIT_OK
    assert "plot.png" in capsys.readouterr().out
    assert (a / "plot.png").is_file()


def test_mixed_modes_compare_speed_errors(tmp_path):
    """A speed and a position run on the same axes: both errors are speed errors in km/h."""
    rs = onepedal.simulate("paper-speed", overrides=SHORT)
    rp = onepedal.simulate("paper-position", overrides=SHORT)
    fig = plot_runs([rs, rp], what="tracking")
    err = fig.axes[1]
    yp = [np.asarray(ln.get_ydata(), float) for ln in _lines(err, RUN_COLORS[1])]
    assert any(np.allclose(y, (rp.trace["v"] - rp.trace["v_ref"]) * KMH) for y in yp)
    assert err.get_ylabel() == "error [km/h]"


@pytest.mark.parametrize("argv, message", [
    (["--what", "tracking,fun"], "unknown fun"),
    (["--out", "x.nope"], "unknown figure format 'nope'"),
])
def test_bad_options_exit_2(run_dirs, tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in run_dirs[0].iterdir())
    assert main(["plot", str(run_dirs[0]), *argv]) == EXIT_BAD_INPUT
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [] and sorted(p.name for p in run_dirs[0].iterdir()) == before


def test_a_metrics_only_run_or_a_missing_dir_exits_2(tmp_path, capsys):
    d = tmp_path / "m"
    assert main(["run", "paper-speed", "--no-trace", "-q", "--set", "sim.t_end=2", "--out", str(d)]) == EXIT_OK
    assert main(["plot", str(d)]) == EXIT_BAD_INPUT
    assert "has no trace" in capsys.readouterr().err and not (d / "plot.png").exists()
    assert main(["plot", str(tmp_path / "nowhere")]) == EXIT_BAD_INPUT
    assert "does not exist" in capsys.readouterr().err


def test_labels_and_the_directory_names_tell_two_runs_apart(tmp_path, capsys):
    import matplotlib.image as mpimg

    a, b = tmp_path / "wet", tmp_path / "dry"
    for d, D in ((a, 0.3), (b, 0.9)):
        assert main(["run", "paper-speed", "-q", "--set", "sim.t_end=5", "--set", f"tire.D={D}",
                     "--set", f"controller.mu_usable={0.9 * D:g}", "--out", str(d)]) == EXIT_OK
    fig = plot_runs([a, b], "tracking")
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["paper-speed [fcts] wet",
                                                                          "paper-speed [fcts] dry"]
    out = tmp_path / "roads.png"
    assert main(["plot", str(a), str(b), "--labels", "mu 0.3,mu 0.9", "--what", "slip,slip", "--out", str(out),
                 "-q"]) == EXIT_OK
    assert mpimg.imread(out).shape[0] == round(plot_runs([a, b], "slip").get_figheight() * 150)  # slip once
    assert main(["plot", str(a), str(b), "--labels", "only one"]) == EXIT_BAD_INPUT
    assert "1 labels for 2 run directories" in capsys.readouterr().err


def test_a_pedal_run_has_no_empty_error_panel():
    r = onepedal.simulate("liftoff-ice", controller="raw")
    fig = plot_runs(r, ["tracking", "torque"])
    assert len(fig.axes) == 2  # speed and torque: no tracking error to draw
    assert "no reference" in fig.axes[0].get_title()


def test_a_file_given_as_run_dir_is_named(run_dirs, capsys):
    assert main(["plot", str(run_dirs[0] / "metrics.json")]) == EXIT_BAD_INPUT
    assert "metrics.json is a file" in capsys.readouterr().err
