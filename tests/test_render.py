"""Smoke tests of the offline renderer (software OpenGL: keep frame counts tiny)."""

import os

os.environ["MUJOCO_GL"] = "egl"  # before anything imports mujoco

from dataclasses import dataclass

import numpy as np
import pytest

imageio = pytest.importorskip("imageio.v2")
pytest.importorskip("mujoco")

from f1_env.viz import render  # noqa: E402

W, H = 160, 128  # small frames: rendering is software-only on CI


@dataclass
class OvalTrack:
    """Stand-in for f1_env.track.Track: a stadium of two straights and two semicircles."""

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    half_width_left_m: np.ndarray
    half_width_right_m: np.ndarray
    length_m: float
    closed: bool = True
    name: str = "oval"


def oval_track(straight_m=300.0, radius_m=80.0, ds_m=2.0, half_width_m=6.0) -> OvalTrack:
    length = 2 * straight_m + 2 * np.pi * radius_m
    n = int(round(length / ds_m)) + 1
    s = np.linspace(0.0, length, n)
    x, y, h = np.empty(n), np.empty(n), np.empty(n)
    arc = np.pi * radius_m
    for i, si in enumerate(s):
        if si < straight_m:  # bottom straight, heading +x
            x[i], y[i], h[i] = si, -radius_m, 0.0
        elif si < straight_m + arc:  # right-hand end, turning left
            a = (si - straight_m) / radius_m - np.pi / 2
            x[i], y[i] = straight_m + radius_m * np.cos(a), radius_m * np.sin(a)
            h[i] = a + np.pi / 2
        elif si < 2 * straight_m + arc:  # top straight, heading -x
            d = si - straight_m - arc
            x[i], y[i], h[i] = straight_m - d, radius_m, np.pi
        else:
            a = (si - 2 * straight_m - arc) / radius_m + np.pi / 2
            x[i], y[i], h[i] = radius_m * np.cos(a), radius_m * np.sin(a), a + np.pi / 2
    x[-1], y[-1], h[-1] = x[0], y[0], h[0] + 2 * np.pi
    hw = np.full(n, half_width_m)
    return OvalTrack(s, x, y, np.arctan2(np.sin(h), np.cos(h)), hw, hw.copy(), float(length))


def lap_trajectory(track, speed_mps=60.0, rate_hz=20.0, duration_s=1.0):
    """Car driving the centreline at constant speed, sampled at ``rate_hz``."""
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    s = (10.0 + speed_mps * t) % track.length_m
    yaw = np.interp(s, track.s_m, np.unwrap(track.heading_rad))
    return dict(
        t_s=t,
        x_m=np.interp(s, track.s_m, track.x_m),
        y_m=np.interp(s, track.s_m, track.y_m),
        yaw_rad=yaw,
    )


@pytest.fixture(scope="module")
def track():
    return oval_track()


@pytest.fixture(scope="module")
def scene(track):
    with render.TrackScene(track, W, H) as sc:
        yield sc


def test_render_trajectory_frames_and_mp4(track, tmp_path):
    traj = lap_trajectory(track, duration_s=1.0)
    n = len(traj["t_s"])
    frames = render.render_trajectory(
        track,
        **traj,
        steer_rad=np.full(n, 0.05),
        speed_mps=np.full(n, 60.0),
        gear=np.full(n, 6),
        fps=10,
        width=W,
        height=H,
    )
    assert len(frames) == 11  # 1 s at 10 frames/s, both ends included
    for f in frames:
        assert f.shape == (H, W, 3) and f.dtype == np.uint8
    f0 = frames[0].astype(float)
    assert f0.std() > 20.0
    # Chase camera: sky on top, road and car at the bottom centre; they must differ clearly.
    sky = f0[: H // 8, W // 3 : 2 * W // 3].mean(axis=(0, 1))
    road = f0[3 * H // 4 :, 2 * W // 5 : 3 * W // 5].mean(axis=(0, 1))
    assert np.abs(sky - road).sum() > 60.0
    assert sky[2] > sky[0]  # the top is sky blue, not grass or road
    assert not np.array_equal(frames[0], frames[-1])  # the clock and the trail move

    path = tmp_path / "lap.mp4"
    assert render.write_mp4(path, frames, fps=10) == os.fspath(path)
    back = imageio.mimread(path)
    assert len(back) == len(frames) and back[0].shape == (H, W, 3)
    assert [p.name for p in tmp_path.iterdir()] == ["lap.mp4"]  # no temporary left behind


def test_time_scale_and_max_frames(track):
    traj = lap_trajectory(track, duration_s=2.0)
    frames = list(
        render.trajectory_frames(
            track, **traj, fps=5, time_scale=4.0, width=W, height=H, inset=False
        )
    )
    assert len(frames) == 3  # sim times 0.0, 0.8, 1.6 s
    frames = render.render_trajectory(track, **traj, fps=30, max_frames=2, width=W, height=H)
    assert len(frames) == 2


def test_different_poses_differ(scene, track):
    a = scene.frame(track.x_m[5], track.y_m[5], track.heading_rad[5])
    b = scene.frame(track.x_m[5], track.y_m[5], track.heading_rad[5], steer_rad=0.3)
    c = scene.frame(track.x_m[200], track.y_m[200], track.heading_rad[200] + 0.4)
    again = scene.frame(track.x_m[5], track.y_m[5], track.heading_rad[5])
    assert np.array_equal(a, again)  # deterministic
    assert not np.array_equal(a, b)  # steering is drawn
    assert np.abs(a.astype(int) - c.astype(int)).mean() > 5.0


def test_bad_inputs_raise(track, scene, tmp_path):
    traj = lap_trajectory(track, duration_s=0.5)
    with pytest.raises(ValueError, match="y_m"):
        render.render_trajectory(track, **{**traj, "y_m": traj["y_m"][:-1]}, width=W, height=H)
    bad = traj["yaw_rad"].copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="yaw_rad"):
        render.render_trajectory(track, **{**traj, "yaw_rad": bad}, width=W, height=H)
    with pytest.raises(ValueError, match="fps"):
        render.render_trajectory(track, **traj, fps=0, width=W, height=H)
    with pytest.raises(ValueError, match="t_s"):
        render.render_trajectory(track, [], [], [], [], width=W, height=H)
    with pytest.raises(ValueError, match="speed_mps"):
        render.render_trajectory(track, **traj, speed_mps=np.ones(3), width=W, height=H)
    with pytest.raises(ValueError, match="x_m"):
        scene.frame(np.inf, 0.0, 0.0)
    with pytest.raises(ValueError, match="empty"):
        render.write_mp4(tmp_path / "none.mp4", [])
    assert list(tmp_path.iterdir()) == []
