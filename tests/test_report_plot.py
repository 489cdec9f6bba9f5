"""Run report figure: it is drawn where the data is (the map left; speed, steering, the laps
overlaid and the errors right, against distance), and bad shapes are refused."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np
import pytest

from fsactors.app.report_plot import plot_report, report_figure

MAP = (slice(None), slice(0, 1000))  # image rows, columns of the map panel (left)
ERRORS = (slice(900, None), slice(1050, None))  # the error panel (bottom right)


def circuit(n: int = 300, seed: int = 0):
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    cones = np.r_[np.c_[12 * np.cos(th), 12 * np.sin(th)], np.c_[9 * np.cos(th), 9 * np.sin(th)]]
    color = np.r_[np.zeros(40, int), np.ones(40, int)]
    t = np.linspace(0, 2 * np.pi, n)
    traj = np.c_[10.5 * np.cos(t), 10.5 * np.sin(t)]
    est = traj + rng.normal(0, 0.1, traj.shape)
    return dict(track_cones_xy=cones, track_cones_color=color,
                cone_map_xy=cones + rng.normal(0, 0.05, cones.shape), cone_map_color=color,
                path_xy=traj, trajectory_xy=traj, speeds=3 + np.sin(t), est_xy=est,
                distance_m=10.5 * t, loc_err_m=np.linalg.norm(est - traj, axis=1),
                cross_track_m=0.2 * np.sin(3 * t))


def test_plot_has_both_panels_with_content(tmp_path):
    out = plot_report(tmp_path / "sub" / "report.png", **circuit())
    img = mpimg.imread(out)
    h, w = img.shape[:2]
    assert (w, h) == (1870, 1100)
    rgb = img[..., :3]
    ink = (rgb < 0.9).any(axis=2)
    # cones (blue), the trajectory's viridis colours, and the error curves are all drawn
    blue = (rgb[..., 2] > 0.8) & (rgb[..., 0] < 0.3) & (rgb[..., 1] < 0.5)
    assert blue[MAP].sum() > 300  # blue cones in the map panel
    red = (rgb[..., 0] > 0.7) & (rgb[..., 1] < 0.3) & (rgb[..., 2] < 0.3)
    assert red[ERRORS].sum() > 500  # localisation error curve in the error panel
    assert ink[ERRORS].mean() > 0.03 and ink[MAP].mean() > 0.05


def test_cones_hit_are_marked(tmp_path):
    """Red crosses where cones were hit: more strong red in the track panel than without."""
    def red_in_track(path):
        rgb = mpimg.imread(path)[..., :3]
        red = (rgb[..., 0] > 0.7) & (rgb[..., 1] < 0.3) & (rgb[..., 2] < 0.3)
        return red[MAP].sum()

    args = circuit()
    args["est_xy"] = None  # the estimate is drawn in red too
    plain = red_in_track(plot_report(tmp_path / "a.png", **args))
    marked = red_in_track(plot_report(tmp_path / "b.png", hit_xy=np.array([[12.0, 0.0], [0.0, 9.0]]),
                                      **args))
    assert marked > plain + 100
    with pytest.raises(ValueError, match="hit_xy must be"):
        plot_report(tmp_path / "c.png", hit_xy=np.zeros((2, 3)), **args)


def test_without_estimate_or_map_still_plots(tmp_path):
    args = circuit()
    args.update(est_xy=None, cone_map_xy=None, cone_map_color=None, path_xy=None)
    args["speeds"] = args["speeds"].copy()
    args["speeds"][10:20] = np.nan  # gaps are left out, not fatal
    assert plot_report(tmp_path / "r.png", **args).stat().st_size > 10_000


@pytest.mark.parametrize("field,value,match", [
    ("trajectory_xy", np.zeros((10, 3)), "trajectory_xy must be"),
    ("speeds", np.zeros(7), "speeds has 7 samples"),
    ("cross_track_m", np.zeros(299), "cross_track_m has 299"),
    ("est_xy", np.zeros((5, 2)), "est_xy has 5 points"),
    ("track_cones_color", np.zeros(3, int), "80 cones but 3 colours"),
])
def test_mismatched_inputs_are_refused(tmp_path, field, value, match):
    args = circuit()
    args[field] = value
    with pytest.raises(ValueError, match=match):
        plot_report(tmp_path / "bad.png", **args)
    assert not (tmp_path / "bad.png").exists()


def test_speed_and_steering_against_distance_with_lap_marks_and_laps_overlaid():
    args = circuit()
    t = np.linspace(0, 2 * np.pi, 300)
    end = args["distance_m"][-1]
    laps = [(0.0, end / 2, "lap 1: 5.00 s"), (end / 2, end, "lap 2: 4.80 s")]
    fig = report_figure(**args, steering_rad=0.2 * np.sin(2 * t), laps=laps)
    try:
        ax_map, ax_v, ax_s, ax_lap, ax_err = fig.axes[:5]
        labels = [a.get_ylabel() for a in (ax_map, ax_v, ax_s, ax_lap, ax_err)]
        assert labels == ["y north [m]", "speed [m/s]", "steering [deg]", "speed [m/s]",
                          "error [m]"]  # one unit style: quantity [unit]
        assert ax_err.get_xlabel() == "distance driven [m]"
        # steering in degrees, against distance driven
        steer = ax_s.get_lines()[0].get_ydata()
        assert np.nanmax(steer) == pytest.approx(np.degrees(0.2), rel=0.01)
        # a dashed mark at each lap end on the speed, steering and error panels
        for a in (ax_v, ax_s, ax_err):
            marks = [ln for ln in a.get_lines() if ln.get_linestyle() == "--"]
            assert [ln.get_xdata()[0] for ln in marks] == pytest.approx([end / 2, end])
        assert {t.get_text() for t in ax_v.texts} == {"lap 1: 5.00 s", "lap 2: 4.80 s"}
        # the laps overlaid from 0 m into each lap, one line each with its time in the legend
        overlaid = ax_lap.get_lines()
        assert len(overlaid) == 2 and all(0.0 <= ln.get_xdata()[0] < 0.5 for ln in overlaid)
        assert [x.get_text() for x in ax_lap.get_legend().get_texts()] == [b[2] for b in laps]
        # the estimate is a thin dotted line over the thick speed-coloured one
        est = [ln for ln in ax_map.get_lines() if ln.get_linestyle() == ":"]
        assert len(est) == 1 and est[0].get_linewidth() < 1.0
        assert ax_map.collections[-1].get_linewidth()[0] > 3 * est[0].get_linewidth()
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    with pytest.raises(ValueError, match="steering_rad has 3"):
        report_figure(**args, steering_rad=np.zeros(3))
    with pytest.raises(ValueError, match="lap bounds"):
        report_figure(**args, laps=[(5.0, 1.0, "backwards")])


def test_a_mission_without_a_referee_gets_its_report_figure(tmp_path):
    """Inspection's simulator has no referee (``cones_hit_xy`` None): its run still ends with a
    report and a figure (the figure once raised on the missing hits and failed the run)."""
    from fsactors.app.mission_run import RunOptions, run_mission

    r = run_mission(RunOptions(mission="inspection", runtime="inprocess", record=False,
                               max_time_s=1.0, out=tmp_path))
    assert r["cones_hit_xy"] is None and (tmp_path / "report.png").stat().st_size > 10_000
