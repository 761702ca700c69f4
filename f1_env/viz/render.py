"""Offline rendering of recorded laps: a MuJoCo chase-camera view of the car on the track.

The scene itself (road, kerbs, the car as MJCF) is :mod:`f1_env.viz.scene`.

This is a leaf module: it only reads a track and a recorded trajectory (poses over time) and draws
them. MuJoCo is used purely as a renderer here: the model has no dynamics worth the name, poses are
written into ``mocap``/``qpos`` and only ``mj_forward`` is run. Nothing in physics, track or the
environment may import this module: software OpenGL manages some tens of frames/s at 640x480
(see ``docs/rendering.md``), so render evaluation videos from saved trajectories, never inside
training.

Public API
----------
``TrackScene(track, width, height, *, inset)``
    Builds the scene once; ``frame(x_m, y_m, yaw_rad, steer_rad)`` returns one RGB image.
``trajectory_frames(track, t_s, x_m, y_m, yaw_rad, ...)``
    Validates a recorded trajectory and returns an iterator of video frames (streams, low memory).
``render_trajectory(...)``
    The same frames as a list.
``write_mp4(path, frames, fps)`` / ``save_png(path, frame)``
    Atomic writers (temporary file in the same folder, then ``os.replace``).

Headless OpenGL: ``MUJOCO_GL`` selects MuJoCo's GL backend and is read when ``mujoco`` is first
imported, so it is defaulted to ``egl`` here before the (lazy) import.

Track interface (duck-typed, e.g. ``f1_env.track.Track``): float64 arrays on a uniform grid
``s_m``, ``x_m``, ``y_m``, ``heading_rad``, ``half_width_left_m``, ``half_width_right_m`` (N,),
with left = +normal = (-sin h, cos h); ``length_m`` (float), ``closed`` (bool), ``name`` (str).
For closed tracks the last sample repeats the first.
"""

from __future__ import annotations

import math
import os
from typing import Iterable, Iterator, Mapping

# Must precede the first ``import mujoco`` anywhere in the process to take effect.
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from PIL import Image

from f1_env.util.atomic import replacing
from f1_env.viz.overlay import Minimap, font, text_box
from f1_env.viz.scene import (
    CAMERA_BACK_M,
    CAMERA_LOOK_AHEAD_M,
    CAMERA_LOOK_HEIGHT_M,
    CAMERA_UP_M,
    CAMERA_YAW_LAG_S,
    Centreline,
    scene_xml,
)

__all__ = [
    "TrackScene",
    "render_trajectory",
    "trajectory_frames",
    "write_mp4",
    "save_png",
]

# --------------------------------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------------------------------


def _import_mujoco():
    backend = os.environ.get("MUJOCO_GL", "")
    try:
        import mujoco
    except Exception as err:  # the GL backend is loaded at import time
        raise RuntimeError(_gl_help(backend, err)) from err
    return mujoco


def _gl_help(backend: str, err: BaseException) -> str:
    return (
        f"could not start MuJoCo's offscreen OpenGL (MUJOCO_GL={backend!r}): "
        f"{str(err).rstrip('.')}. "
        "Headless rendering needs MUJOCO_GL=egl (Mesa's software EGL is enough) set before mujoco "
        "is first imported; if EGL is unavailable, install OSMesa (apt-get install -y libosmesa6) "
        "and run with MUJOCO_GL=osmesa in the environment."
    )


def _yaw_quat(yaw_rad: float) -> np.ndarray:
    return np.array([math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)])


class TrackScene:
    """MuJoCo scene of one track with a stylised F1 car, rendered from a chase camera.

    Args:
        track: track object (see module docstring); read once, the scene keeps no reference.
        width, height: frame size [px]. For H.264 video keep both even (multiples of 16 ideally).
        inset: draw a top-down minimap of the track with trail and car in the top-right corner.

    Building is done once (meshes for road, lines, kerbs, start line); each ``frame`` call then
    sets the car pose and renders. Use as a context manager or call ``close()`` to free the GL
    context.
    """

    def __init__(self, track, width: int = 640, height: int = 480, *, inset: bool = True):
        if int(width) != width or int(height) != height or width < 16 or height < 16:
            raise ValueError(f"width and height must be integers >= 16, got {width}x{height}")
        self.width, self.height = int(width), int(height)
        line = Centreline.from_track(track)
        self.track_name = line.name

        mujoco = _import_mujoco()
        self._mujoco = mujoco
        self._model = mujoco.MjModel.from_xml_string(scene_xml(line, self.width, self.height))
        self._data = mujoco.MjData(self._model)
        try:
            self._renderer = mujoco.Renderer(self._model, self.height, self.width)
        except Exception as err:
            raise RuntimeError(_gl_help(os.environ.get("MUJOCO_GL", ""), err)) from err
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = True
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = True

        car_body = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_BODY, "car")
        self._car_mocap = int(self._model.body_mocapid[car_body])
        self._steer_qpos = [
            int(
                self._model.jnt_qposadr[
                    mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_JOINT, f"steer_{w}")
                ]
            )
            for w in ("fl", "fr")
        ]
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE

        self._minimap = Minimap(line, self.width, self.height) if inset else None
        self._margin_px = max(6, self.width // 80)
        self._font = font(max(10, round(self.height / 27)))

    # -- context management -----------------------------------------------------------------------
    def close(self) -> None:
        renderer = getattr(self, "_renderer", None)
        if renderer is not None:
            renderer.close()
            self._renderer = None

    def __enter__(self) -> TrackScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- drawing ----------------------------------------------------------------------------------
    def frame(
        self,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        steer_rad: float = 0.0,
        *,
        trail_xy: np.ndarray | None = None,
        overlay: Mapping[str, str] | None = None,
        camera_yaw_rad: float | None = None,
    ) -> np.ndarray:
        """Render the car at a pose.

        Args:
            x_m, y_m: CG position in the world [m].
            yaw_rad: heading of the car's x axis, counter-clockwise from world x [rad].
            steer_rad: front-wheel steer angle, + = left [rad].
            trail_xy: (K, 2) world points [m] of the path so far, drawn on the inset.
            overlay: text rows {label: value} drawn top-left, e.g. {"speed": "287 km/h"}.
            camera_yaw_rad: direction the chase camera looks [rad]; defaults to ``yaw_rad``.

        Returns:
            (height, width, 3) uint8 RGB image.
        """
        if self._renderer is None:
            raise RuntimeError("TrackScene is closed")
        pose = {"x_m": x_m, "y_m": y_m, "yaw_rad": yaw_rad, "steer_rad": steer_rad}
        if camera_yaw_rad is not None:
            pose["camera_yaw_rad"] = camera_yaw_rad
        for name, v in pose.items():
            if not np.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
        cam_yaw = float(yaw_rad if camera_yaw_rad is None else camera_yaw_rad)
        mujoco = self._mujoco

        self._data.mocap_pos[self._car_mocap] = (x_m, y_m, 0.0)
        self._data.mocap_quat[self._car_mocap] = _yaw_quat(yaw_rad)
        for adr in self._steer_qpos:
            self._data.qpos[adr] = steer_rad
        mujoco.mj_forward(self._model, self._data)

        # Camera 12 m behind and 4.5 m above the car, looking at a point 10 m ahead of it.
        c, s = math.cos(cam_yaw), math.sin(cam_yaw)
        eye = np.array([x_m - CAMERA_BACK_M * c, y_m - CAMERA_BACK_M * s, CAMERA_UP_M])
        target = np.array(
            [x_m + CAMERA_LOOK_AHEAD_M * c, y_m + CAMERA_LOOK_AHEAD_M * s, CAMERA_LOOK_HEIGHT_M]
        )
        view = target - eye
        dist = float(np.linalg.norm(view))
        self._camera.lookat[:] = target
        self._camera.distance = dist
        self._camera.azimuth = math.degrees(cam_yaw)
        self._camera.elevation = math.degrees(math.asin(view[2] / dist))

        self._renderer.update_scene(self._data, camera=self._camera)
        rgb = self._renderer.render()
        if self._minimap is None and not overlay:
            return np.array(rgb, dtype=np.uint8, copy=True)

        img = Image.fromarray(rgb)
        m = self._margin_px
        if self._minimap is not None:
            inset = self._minimap.draw(trail_xy, (x_m, y_m))
            img.paste(inset, (self.width - inset.size[0] - m, m), inset)
        if overlay:
            box = text_box(overlay, self._font, pad=max(4, self.width // 110))
            img.paste(box, (m, m), box)
        return np.asarray(img, dtype=np.uint8).copy()


# --------------------------------------------------------------------------------------------------
# Trajectories
# --------------------------------------------------------------------------------------------------


def _trajectory_array(name: str, a, n: int | None) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} samples but t_s has {n}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def _checked_trajectory(t_s, x_m, y_m, yaw_rad, steer_rad, speed_mps, gear):
    """The trajectory's arrays as float64, checked (the yaw unwrapped; optional ones None)."""
    t = _trajectory_array("t_s", t_s, None)
    n = t.shape[0]
    if n == 0:
        raise ValueError("t_s is empty: the trajectory needs at least one sample")
    if n > 1 and np.any(np.diff(t) <= 0.0):
        raise ValueError("t_s must be strictly increasing")
    optional = lambda name, a: None if a is None else _trajectory_array(name, a, n)
    return (
        t,
        _trajectory_array("x_m", x_m, n),
        _trajectory_array("y_m", y_m, n),
        np.unwrap(_trajectory_array("yaw_rad", yaw_rad, n)),
        optional("steer_rad", steer_rad),
        optional("speed_mps", speed_mps),
        optional("gear", gear),
    )


def _camera_yaw(yaw_rad: np.ndarray, dt_s: float) -> np.ndarray:
    """The chase camera's heading per frame: the car's, through a first-order lag of
    ``CAMERA_YAW_LAG_S`` (so that the view does not snap with every steering correction)."""
    alpha = 1.0 - math.exp(-dt_s / CAMERA_YAW_LAG_S)
    cam_yaw = np.empty(len(yaw_rad))
    cam_yaw[0] = yaw_rad[0]
    for k in range(1, len(yaw_rad)):
        cam_yaw[k] = cam_yaw[k - 1] + alpha * (yaw_rad[k] - cam_yaw[k - 1])
    return cam_yaw


def trajectory_frames(
    track,
    t_s,
    x_m,
    y_m,
    yaw_rad,
    steer_rad=None,
    speed_mps=None,
    gear=None,
    *,
    fps: float = 30.0,
    time_scale: float = 1.0,
    width: int = 640,
    height: int = 480,
    inset: bool = True,
    max_frames: int | None = None,
) -> Iterator[np.ndarray]:
    """Video frames of a recorded trajectory, as a lazy iterator (arguments checked immediately).

    Args:
        track: track object (see module docstring).
        t_s: (T,) sample times [s], strictly increasing; any rate (e.g. 20 Hz).
        x_m, y_m: (T,) CG position [m].
        yaw_rad: (T,) heading [rad]; interpolated through its unwrapped angle.
        steer_rad: (T,) front-wheel steer [rad], optional.
        speed_mps: (T,) speed [m/s], optional; shown in km/h.
        gear: (T,) engaged gear, optional; held from the last sample (never interpolated).
        fps: video frame rate [1/s].
        time_scale: sim seconds per video second; frame k shows sim time
            ``t_s[0] + k * time_scale / fps`` (> 1 compresses time).
        width, height: frame size [px].
        inset: draw the track minimap with the trail driven so far.
        max_frames: cap on the number of frames (from the start).

    Yields:
        (height, width, 3) uint8 RGB frames.
    """
    t, x, y, yaw, steer, speed, gears = _checked_trajectory(
        t_s, x_m, y_m, yaw_rad, steer_rad, speed_mps, gear
    )
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    if not (np.isfinite(time_scale) and time_scale > 0):
        raise ValueError(f"time_scale must be a positive number, got {time_scale}")
    if max_frames is not None and (int(max_frames) != max_frames or max_frames < 1):
        raise ValueError(f"max_frames must be a positive integer or None, got {max_frames}")
    Centreline.from_track(track)  # fail now on a bad track, not at the first frame
    if int(width) != width or int(height) != height or width < 16 or height < 16:
        raise ValueError(f"width and height must be integers >= 16, got {width}x{height}")

    dt_sim = time_scale / fps
    n_frames = int(math.floor((t[-1] - t[0]) / dt_sim + 1e-9)) + 1
    if max_frames is not None:
        n_frames = min(n_frames, int(max_frames))
    t_frames = t[0] + dt_sim * np.arange(n_frames)
    n = t.shape[0]
    # Interpolation needs at least two samples; a single sample is a still frame.
    interp = (lambda a: np.interp(t_frames, t, a)) if n > 1 else (lambda a: np.full(n_frames, a[0]))
    xf, yf, yawf = interp(x), interp(y), interp(yaw)
    steerf = interp(steer) if steer is not None else np.zeros(n_frames)
    speedf = interp(speed) if speed is not None else None
    last = np.clip(np.searchsorted(t, t_frames, side="right") - 1, 0, n - 1)
    cam_yaw = _camera_yaw(yawf, dt_sim)
    xy = np.stack([x, y], axis=1)

    frames = dict(x=xf, y=yf, yaw=yawf, steer=steerf, cam_yaw=cam_yaw, t=t_frames, last=last)
    return _frames(track, width, height, inset, frames, xy, speedf, gears)


def _frames(track, width, height, inset, f, xy, speed, gears) -> Iterator[np.ndarray]:
    """The frames of :func:`trajectory_frames` from the poses ``f`` at the frame times.
    The GL context is created on the first frame, so an unused iterator holds none."""
    with TrackScene(track, width, height, inset=inset) as scene:
        for k in range(len(f["t"])):
            text = {"lap time": f"{f['t'][k]:.2f} s"}
            if speed is not None:
                text["speed"] = f"{speed[k] * 3.6:.0f} km/h"
            if gears is not None:
                text["gear"] = str(int(round(gears[f["last"][k]])))
            trail = np.vstack([xy[: f["last"][k] + 1], [[f["x"][k], f["y"][k]]]]) if inset else None
            yield scene.frame(
                f["x"][k],
                f["y"][k],
                f["yaw"][k],
                f["steer"][k],
                trail_xy=trail,
                overlay=text,
                camera_yaw_rad=f["cam_yaw"][k],
            )


def render_trajectory(track, *args, **kwargs) -> list[np.ndarray]:
    """All frames of :func:`trajectory_frames` (same arguments) as a list of (H, W, 3) uint8
    arrays.

    A frame at 640x480 is 0.9 MB; for long videos stream ``trajectory_frames`` into ``write_mp4``.
    """
    return list(trajectory_frames(track, *args, **kwargs))


# --------------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------------


def _check_frame(frame, shape=None) -> np.ndarray:
    f = np.asarray(frame)
    if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
        raise ValueError(f"frames must be (H, W, 3) uint8, got shape {f.shape} dtype {f.dtype}")
    if shape is not None and f.shape != shape:
        raise ValueError(f"all frames must have the same shape; got {f.shape} after {shape}")
    return f


def write_mp4(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float = 30.0) -> str:
    """Write frames to an H.264 MP4 atomically; returns the path.

    Args:
        path: destination file; written under a temporary name in the same folder, then renamed,
            so a failure never leaves a half-written video at ``path``.
        frames: iterable of (H, W, 3) uint8 frames of one size (a list or ``trajectory_frames``).
        fps: frame rate [1/s].
    """
    import imageio.v2 as imageio

    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    path = os.fspath(path)
    n = 0
    with replacing(path, ".mp4") as tmp:
        writer = None
        shape = None
        try:
            for frame in frames:
                f = _check_frame(frame, shape)
                shape = f.shape
                # yuv420p needs even sizes; pad by edge replication instead of letting imageio
                # rescale. macro_block_size=2 then matches exactly and imageio neither resizes
                # nor warns.
                if f.shape[0] % 2 or f.shape[1] % 2:
                    f = np.pad(f, ((0, f.shape[0] % 2), (0, f.shape[1] % 2), (0, 0)), mode="edge")
                if writer is None:
                    writer = imageio.get_writer(
                        str(tmp),
                        format="FFMPEG",
                        fps=float(fps),
                        codec="libx264",
                        pixelformat="yuv420p",
                        macro_block_size=2,
                        quality=8,
                        ffmpeg_log_level="error",
                    )
                writer.append_data(f)
                n += 1
        finally:
            if writer is not None:
                writer.close()
        if n == 0:
            raise ValueError("frames is empty: nothing to write")
    return path


def save_png(path: str | os.PathLike, frame: np.ndarray) -> str:
    """Save one (H, W, 3) uint8 frame as PNG, atomically; returns the path."""
    path = os.fspath(path)
    f = _check_frame(frame)
    with replacing(path, ".png") as tmp:
        Image.fromarray(f).save(tmp, format="PNG")
    return path


def write_lap_video(
    path: str | os.PathLike,
    track,
    trajectory,
    *,
    fps: float = 30.0,
    time_scale: float = 1.0,
    width: int = 640,
    height: int = 480,
    inset: bool = True,
    max_frames: int | None = None,
) -> str:
    """Render a recorded :class:`f1_env.envs.simulate.Trajectory` on ``track`` to an MP4 at
    ``path``.

    ``time_scale > 1`` compresses time (2.0: a 50 s lap plays in 25 s). Returns the path.
    """
    tj = trajectory
    frames = trajectory_frames(
        track,
        tj.time_s,
        tj.x_m,
        tj.y_m,
        tj.yaw_rad,
        steer_rad=tj.steer_rad,
        speed_mps=tj.speed_mps,
        gear=tj.gear,
        fps=fps,
        time_scale=time_scale,
        width=width,
        height=height,
        inset=inset,
        max_frames=max_frames,
    )
    return write_mp4(path, frames, fps=fps)
