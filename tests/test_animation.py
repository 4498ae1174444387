"""`pendubot animate` (pendubot/run/animation.py): a GIF of the two links from a run's time series."""
import math

from PIL import Image
import pytest

from pendubot.cli import main
from pendubot.run.animation import animate, link_points, read_timeseries

pytestmark = pytest.mark.fast


def write_series(path, seconds=1.0, step=0.01, mode=True):
    n = int(round(seconds / step)) + 1
    lines = ["time,plant.q1,plant.q2" + (",supervisor.mode" if mode else "")]
    for k in range(n):
        t = k * step
        row = f"{t!r},{-math.pi / 2 + t!r},{0.5 * t!r}"
        lines.append(row + (f",{int(t > 0.5)}" if mode else ""))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_link_points_follow_the_plants_angles():
    xs, ys = link_points(math.pi / 2, 0.0, 0.3, 0.4)            # upright
    assert abs(xs[2]) < 1e-15 and ys == (0.0, 0.3, 0.7)
    xs, ys = link_points(0.0, math.pi / 2, 0.3, 0.4)            # link 1 horizontal, link 2 up
    assert (xs[1], ys[1]) == (0.3, 0.0) and abs(xs[2] - 0.3) < 1e-15 and abs(ys[2] - 0.4) < 1e-15


def test_a_gif_with_one_frame_per_playback_step(tmp_path):
    series = read_timeseries(write_series(tmp_path / "timeseries.csv"))
    out = animate(series, tmp_path / "a.gif", supervisor="supervisor", speed=2.0, fps=10)
    with Image.open(out) as gif:
        # 1 s of 0.01 s steps at twice real time and 10 frames/s: every 20th point, 101 points -> 6 frames
        assert gif.format == "GIF" and gif.n_frames == 6
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []   # no temporary file left


def test_the_command_names_what_is_missing(tmp_path, capsys):
    write_series(tmp_path / "timeseries.csv", mode=False)
    assert main(["animate", str(tmp_path), "--plant", "arm", "--fps", "5"]) == 2
    assert "has no column arm.q1; name the plant instance with --plant" in capsys.readouterr().err
    assert main(["animate", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["animate", str(tmp_path), "--speed", "0"]) == 2
    assert "must be positive" in capsys.readouterr().err
    assert main(["animate", str(tmp_path), "--fps", "5", "--speed", "4"]) == 0   # no supervisor column: one colour
    assert (tmp_path / "animation.gif").is_file()
