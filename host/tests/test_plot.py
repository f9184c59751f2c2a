"""hatlink plot: the Fig. 3-style figure for any capture."""

import numpy as np
import pytest

import hatlink
from hatlink.cli import main
from hatlink.demo import run_demo
from hatlink.rerun import session_from_capture
from hatlink.plotting import MODE_COLORS, plot_session


def _png(path):
    from matplotlib.image import imread

    return imread(str(path))[:, :, :3]


def _has_colour(img, hex_colour, alpha, tol=0.01):
    """Pixels of a mode span: the mode colour at ``alpha`` over white."""
    c = np.array([int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    want = alpha * c + (1 - alpha) * 1.0
    return int((np.abs(img - want).max(axis=2) < tol).sum())


@pytest.fixture(scope="module")
def demo_capture(tmp_path_factory):
    out = tmp_path_factory.mktemp("plot")
    res = run_demo("sim:blanket", capture=out / "s.hcap", figure=None)
    return res, out / "s.hcap"


def test_plot_command_draws_a_demo_capture(demo_capture, tmp_path, capsys):
    res, cap = demo_capture
    out = tmp_path / "fig.png"
    assert main(["plot", str(cap), "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "4 mode switches" in said and "0 lost" in said
    img = _png(out)
    assert img.shape[:2] == (880, 1320)
    # the modes of the session show as coloured spans, wrist (never used) does not
    for mode in ("drive", "arm", "gripper"):
        assert _has_colour(img, MODE_COLORS[mode], 0.16) > 5000, mode
    assert _has_colour(img, MODE_COLORS["wrist"], 0.16) < 500
    # pitch and roll curves are drawn
    assert _has_colour(img, "#1f77b4", 1.0, tol=0.08) > 500
    assert _has_colour(img, "#ff7f0e", 1.0, tol=0.08) > 500


def test_plot_any_capture_without_decisions(tmp_path, capsys):
    """A capture recorded by the link (no teleop events): start 1 s after the
    first usable frame, each shake selects the next mode."""
    cap = tmp_path / "rec.hcap"
    with hatlink.open("sim:blanket", record=str(cap), queue_size=100000) as hat:
        n = sum(1 for _ in hat)
    assert n > 900
    session, rec = session_from_capture(cap)
    assert [b for _, _, b in session.mode_switches] == ["arm", "wrist", "gripper", "drive"]
    first = rec.frame_t[rec.valid][0]
    assert rec.start_t == pytest.approx(first + 1.0)
    assert "active" in rec.tick_state
    assert main(["plot", str(cap)]) == 0
    assert (tmp_path / "rec.png").stat().st_size > 20000
    assert "4 mode switches" in capsys.readouterr().out


def test_a_capture_that_begins_while_the_hat_boots_still_starts(tmp_path):
    """Its first 2 s are sensor-fault frames (a BNO055 not yet fusing): the assumed start
    comes 1 s after the first usable frame, so the re-run calibrates and then moves (a start
    at 1 s of session time fell among the fault frames and nothing ever moved)."""
    import numpy as np

    from hatlink import capture
    from hatlink.orientation import euler_to_quat
    from hatlink.protocol import FLAG_SENSOR_FAULT, Frame, encode

    cap = tmp_path / "boot.hcap"
    t0 = 1_765_750_000.0
    with capture.CaptureWriter(cap, capture.CaptureHeader(url="ble:HAT-1", transport="ble")) as w:
        w.write_event(t0, "connected")
        for i in range(200):
            t = i * 0.05
            pitch = 30.0 if t > 6.0 else 0.0
            q = np.round(euler_to_quat(0.0, pitch, 0.0) * 16384).astype(int).tolist()
            flags = FLAG_SENSOR_FAULT if t < 2.0 else 0
            w.write(t0 + t, encode(Frame(i, 1000 + i * 50, *q, 0xFF, flags)))
    session, rec = session_from_capture(cap)
    assert rec.start_t == pytest.approx(3.0)
    assert rec.velocities["base_translate"].max() > 0.0  # forward tilt after 6 s drove forward


def test_plot_missing_capture_is_a_clear_error(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nope.hcap")]) == 1
    assert "no capture file" in capsys.readouterr().err


def test_plot_session_record_directly(demo_capture, tmp_path):
    res, _ = demo_capture
    p = plot_session(res.record, tmp_path / "r.png")
    assert p.stat().st_size > 20000
    # saturation: the drive phase at -52° pitch commands full speed backwards
    v = res.record.velocities["base_translate"] / res.record.limits["base_translate"]
    assert v.min() == pytest.approx(-1.0)


def test_plot_of_a_truncated_capture_warns_once(demo_capture, tmp_path):
    import subprocess
    import sys

    _, cap = demo_capture
    cut = tmp_path / "cut.hcap"
    data = cap.read_bytes()
    cut.write_bytes(data[: len(data) // 2 - 3])
    p = subprocess.run([sys.executable, "-m", "hatlink", "plot", str(cut), "-o", str(tmp_path / "c.png")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stderr.count("truncated record") + p.stderr.count("damaged record") == 1, p.stderr
    assert (tmp_path / "c.png").stat().st_size > 10000


# ---------------------------------------------------------------- the figure's parts


def _canvas(fig):
    """The drawn figure as an RGB float array, row 0 at the top (as in the PNG)."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].astype(float) / 255.0


def _pixel(fig, ax, x, y):
    """(row, column) in :func:`_canvas` of data point (x, y) of ``ax``."""
    px, py = ax.transData.transform((x, y))
    return int(round(fig.bbox.height - py)), int(round(px))


def _blend(hex_colour, alpha, under=(1.0, 1.0, 1.0)):
    c = np.array([int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    return alpha * c + (1 - alpha) * np.asarray(under)


def _near(img, colour, tol=0.02):
    return np.abs(img - colour).max(axis=-1) < tol


def test_saturation_band_keeps_the_mode_colour_true(demo_capture):
    """The saturation region is hatched, not tinted: inside it, in arm mode, the
    background is the arm colour itself (with red hatch lines), never the
    olive that a red tint over green makes."""
    from hatlink.plotting import MODE_ALPHA, SATURATION_COLOR, session_figure

    res, _ = demo_capture
    rec = res.record
    fig = session_figure(rec)
    img = _canvas(fig)
    ax_t = fig.axes[0]
    spos = min(rec.pitch_band[3], rec.roll_band[3])
    arm = [(a, b) for a, b, lab in _arm_spans(rec)]
    assert arm, "the blanket task has arm spans"
    a, b = max(arm, key=lambda ab: ab[1] - ab[0])
    r0, c0 = _pixel(fig, ax_t, a + 0.2 * (b - a), ax_t.get_ylim()[1] - 1.0)
    r1, c1 = _pixel(fig, ax_t, b - 0.2 * (b - a), spos + 2.0)
    patch = img[r0:r1, c0:c1]
    assert patch.size > 3 * 400
    arm_colour = _blend(MODE_COLORS["arm"], MODE_ALPHA)
    olive = _blend(SATURATION_COLOR, 0.08, under=arm_colour)  # the old tint over the arm span
    share_true = _near(patch, arm_colour).mean()
    assert share_true > 0.5, share_true
    assert _near(patch, olive, tol=0.01).sum() == 0
    reddish = (patch[..., 0] - patch[..., 1]) > 0.08  # the hatch lines
    assert reddish.mean() > 0.03


def _arm_spans(rec):
    from hatlink.plotting import _spans

    labels = [m if s == "active" else "_" for m, s in zip(rec.tick_mode, rec.tick_state)]
    return [(a, b, lab) for a, b, lab in _spans(rec.tick_t, labels) if lab == "arm"]


def test_band_labels_are_whole_words_inside_the_figure(demo_capture):
    from hatlink.plotting import session_figure

    res, _ = demo_capture
    fig = session_figure(res.record)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = {t.get_text(): t for t in fig.axes[0].texts}
    assert {"dead zone", "saturation"} <= set(texts)
    assert not any("-\n" in s for s in texts)  # no "satur-/ation"
    for name in ("dead zone", "saturation"):
        box = texts[name].get_window_extent(renderer)
        assert box.x1 <= fig.bbox.width - 2, (name, box.x1, fig.bbox.width)  # not cut off at the edge


def test_end_of_stream_stale_ticks_show_as_a_band(demo_capture):
    """The stream ends, the last commands are stale (all zero): a red band at
    least MIN_SPAN_FRACTION of the time axis wide, across the whole panel."""
    from hatlink.plotting import MIN_SPAN_FRACTION, session_figure

    res, _ = demo_capture
    rec = res.record
    assert rec.tick_state[-1] == "stale"
    fig = session_figure(rec)
    img = _canvas(fig)
    ax_v = fig.axes[2]
    for y in (0.6, -0.6):  # well away from the zero line, where the old ticks were
        row, _ = _pixel(fig, ax_v, rec.tick_t[-1], y)
        left = _pixel(fig, ax_v, ax_v.get_xlim()[0], y)[1]
        right = _pixel(fig, ax_v, ax_v.get_xlim()[1], y)[1]
        line = img[row, left:right]
        red = (line[:, 0] - line[:, 2]) > 0.25
        width = int(red[-int(0.05 * len(red)):].sum())  # in the last 5 % of the axis
        assert width >= MIN_SPAN_FRACTION * (right - left) - 2, (y, width)
    legend = [t.get_text() for t in ax_v.get_legend().get_texts()]
    assert "stale / fault: all zero" in legend


def test_gate_interventions_are_marked_and_counted(demo_capture):
    import dataclasses

    from hatlink.plotting import INTERVENTION_COLOR, session_figure

    res, _ = demo_capture
    clean = res.record
    assert clean.interventions == []  # a correct Teleop: the gate never had to act
    marked = dataclasses.replace(clean, interventions=[(12.0, "stale"), (33.3, "switching")])
    counts = {}
    for name, rec in (("clean", clean), ("marked", marked)):
        fig = session_figure(rec)
        img = _canvas(fig)
        legend = [t.get_text() for t in fig.axes[2].get_legend().get_texts()]
        title = fig._suptitle.get_text()
        n = len(rec.interventions)
        label = f"safety gate: {n} intervention{'' if n == 1 else 's'}"
        assert label in legend and title.endswith(label), (legend, title)
        counts[name] = int(_near(img, _blend(INTERVENTION_COLOR, 1.0), tol=0.08).sum())
        if name == "marked":
            ax_v = fig.axes[2]
            for t in (12.0, 33.3):  # a mark on the time axis at each, in every panel
                for ax in fig.axes[:3]:
                    lo, hi = ax.get_ylim()
                    row, col = _pixel(fig, ax, t, lo + 0.3 * (hi - lo))
                    window = img[row - 6 : row + 6, col - 2 : col + 3]
                    assert _near(window, _blend(INTERVENTION_COLOR, 1.0), tol=0.08).any(), (t, ax.get_ylabel())
            row, col = _pixel(fig, ax_v, 12.0, 1.08)  # and the X above the command panel
            assert _near(img[row - 4 : row + 5, col - 4 : col + 5], _blend(INTERVENTION_COLOR, 1.0), tol=0.08).sum() > 20
    assert counts["marked"] > counts["clean"] + 300, counts


def test_plot_of_frames_that_are_all_flagged_draws_without_warnings(tmp_path, recwarn):
    """A capture whose every frame is flagged (the hat's sensor never ready) plots
    without numpy's All-NaN warning and with a y axis of the default size."""
    from hatlink import capture as cap
    from hatlink.protocol import FLAG_SENSOR_FAULT, Frame, encode

    path = tmp_path / "flagged.hcap"
    with cap.CaptureWriter(path, cap.CaptureHeader()) as w:
        for i in range(40):
            w.write(100.0 + 0.05 * i, encode(Frame(i, 50 * i, 0, 0, 0, 0, 0, FLAG_SENSOR_FAULT)))
    assert main(["plot", str(path)]) == 0
    assert (tmp_path / "flagged.png").stat().st_size > 10000
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in recwarn]


# ---------------------------------------------------------------- plot -o never overwrites by surprise


def test_plot_refuses_to_overwrite_without_asking(demo_capture, tmp_path, capsys):
    _, cap = demo_capture
    out = tmp_path / "mine.png"
    out.write_bytes(b"someone's picture")
    assert main(["plot", str(cap), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"{out} exists" in err and "--overwrite" in err
    assert out.read_bytes() == b"someone's picture"
    assert main(["plot", str(cap), "-o", str(out), "--overwrite"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_default_output_is_not_overwritten_either(demo_capture, tmp_path, capsys):
    _, cap = demo_capture
    local = tmp_path / "s.hcap"
    local.write_bytes(cap.read_bytes())
    (tmp_path / "s.png").write_bytes(b"keep")
    assert main(["plot", str(local)]) == 1
    assert "s.png exists" in capsys.readouterr().err
    assert (tmp_path / "s.png").read_bytes() == b"keep"


def test_plot_never_writes_the_figure_over_its_capture(demo_capture, tmp_path, capsys):
    _, cap = demo_capture
    odd = tmp_path / "session.png"  # a capture with a .png name
    odd.write_bytes(cap.read_bytes())
    assert main(["plot", str(odd), "--overwrite"]) == 1
    assert "would replace the capture" in capsys.readouterr().err
    assert odd.read_bytes() == cap.read_bytes()


def test_plot_session_with_overwrite_false_keeps_an_existing_file(demo_capture, tmp_path):
    res, _ = demo_capture
    out = tmp_path / "there.png"
    out.write_bytes(b"x")
    with pytest.raises(FileExistsError):
        plot_session(res.record, out, overwrite=False)
    assert out.read_bytes() == b"x"
    plot_session(res.record, tmp_path / "new.png", overwrite=False)
    assert (tmp_path / "new.png").stat().st_size > 20000
