"""The MuJoCo scene of a track and the car, as MJCF text: the geometry of the road, edge lines,
kerbs and start line (pure NumPy), the car's shapes, and the camera and lighting constants.
:mod:`f1_env.viz.render` builds it once and draws frames from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# --- Car geometry [m]. Car frame: x forward, y left, z up, origin at the CG on the ground.
WHEEL_RADIUS_M = 0.33
FRONT_AXLE_M = 1.95  # ahead of the CG
REAR_AXLE_M = 1.30  # behind the CG
TRACK_WIDTH_M = 1.60  # wheel centre to wheel centre
FRONT_TYRE_WIDTH_M = 0.35
REAR_TYRE_WIDTH_M = 0.40

# --- Chase camera [m]
CAMERA_BACK_M = 12.0
CAMERA_UP_M = 4.5
CAMERA_LOOK_AHEAD_M = 10.0
# Looking at a point slightly above the road keeps more of the road ahead in view.
CAMERA_LOOK_HEIGHT_M = 0.5
# First-order lag of the camera's yaw behind the car's [s of sim time]: the car then shows a little
# of its flank in corners and a spin is visible as a spin, like a broadcast/game chase camera.
CAMERA_YAW_LAG_S = 0.15

# --- Track dressing [m]
EDGE_LINE_WIDTH_M = 0.25
KERB_WIDTH_M = 1.0
KERB_STRIPE_M = 1.5  # length of one red or white block
KERB_MIN_CURVATURE_PER_M = 1.0 / 250.0  # corners tighter than 250 m radius get kerbs
KERB_CURVATURE_SMOOTHING_M = 20.0
CHEQUER_M = 0.5
# Heights above the grass. The gaps are sized to the depth-buffer resolution at a few hundred metres
# with near clip 0.5 m, so distant road does not flicker through the grass (z-fighting).
ROAD_Z_M = 0.02
LINE_Z_M = 0.04
START_Z_M = 0.05
GROUND_MARGIN_M = 3000.0

# MuJoCo scales the near/far clip planes and fog by the model extent; fixing the extent makes
# those distances absolute and independent of the track size.
_EXTENT_M = 10.0
_NEAR_CLIP_M = 0.5
_FAR_CLIP_M = 5000.0
_FOG_START_M = 350.0
_FOG_END_M = 1500.0


# --------------------------------------------------------------------------------------------------
# Track geometry (pure numpy)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Centreline:
    """Validated copy of the track arrays the renderer needs (all SI)."""

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray  # unwrapped
    half_width_left_m: np.ndarray
    half_width_right_m: np.ndarray
    length_m: float
    closed: bool
    name: str

    @classmethod
    def from_track(cls, track) -> Centreline:
        arrays = {}
        names = ("s_m", "x_m", "y_m", "heading_rad", "half_width_left_m", "half_width_right_m")
        for name in names:
            if not hasattr(track, name):
                raise ValueError(f"track has no attribute {name!r}")
            a = np.asarray(getattr(track, name), dtype=np.float64)
            if a.ndim != 1:
                raise ValueError(f"track.{name} must be 1-D, got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"track.{name} contains non-finite values")
            arrays[name] = a
        n = arrays["s_m"].shape[0]
        if n < 2:
            raise ValueError(f"track.s_m needs at least 2 samples, got {n}")
        for name, a in arrays.items():
            if a.shape[0] != n:
                raise ValueError(f"track.{name} has {a.shape[0]} samples, track.s_m has {n}")
        if np.any(np.diff(arrays["s_m"]) <= 0.0):
            raise ValueError("track.s_m must be strictly increasing")
        for name in ("half_width_left_m", "half_width_right_m"):
            if np.any(arrays[name] <= 0.0):
                raise ValueError(f"track.{name} must be positive")
        length_m = float(getattr(track, "length_m", arrays["s_m"][-1] - arrays["s_m"][0]))
        return cls(
            s_m=arrays["s_m"] - arrays["s_m"][0],
            x_m=arrays["x_m"],
            y_m=arrays["y_m"],
            heading_rad=np.unwrap(arrays["heading_rad"]),
            half_width_left_m=arrays["half_width_left_m"],
            half_width_right_m=arrays["half_width_right_m"],
            length_m=length_m,
            closed=bool(getattr(track, "closed", False)),
            name=str(getattr(track, "name", "track")),
        )

    def resample(self, ds_m: float) -> Centreline:
        """Linear resampling at spacing ``ds_m`` (ends kept), for finely striped dressing."""
        n = max(2, int(math.ceil(self.s_m[-1] / ds_m)) + 1)
        s = np.linspace(0.0, self.s_m[-1], n)
        f = lambda a: np.interp(s, self.s_m, a)  # noqa: E731
        return Centreline(
            s,
            f(self.x_m),
            f(self.y_m),
            f(self.heading_rad),
            f(self.half_width_left_m),
            f(self.half_width_right_m),
            self.length_m,
            self.closed,
            self.name,
        )

    def offset_xy(self, lateral_m: np.ndarray) -> np.ndarray:
        """Points at signed lateral offset from the centreline (+ = left) [m], shape (N, 2)."""
        nx, ny = -np.sin(self.heading_rad), np.cos(self.heading_rad)
        return np.stack([self.x_m + lateral_m * nx, self.y_m + lateral_m * ny], axis=1)

    def curvature_per_m(self) -> np.ndarray:
        """Curvature d(heading)/ds [1/m], smoothed over ``KERB_CURVATURE_SMOOTHING_M``."""
        h, s = self.heading_rad, self.s_m
        if self.closed:
            # Periodic central difference; the repeated last sample is the first one.
            dh = np.diff(h)
            ds = np.diff(s)
            k_seg = dh / ds
            k = 0.5 * (k_seg + np.roll(k_seg, 1))
            k = np.append(k, k[0])
        else:
            k = np.gradient(h, s)
        ds_mean = float(np.mean(np.diff(s)))
        win = int(round(KERB_CURVATURE_SMOOTHING_M / ds_mean))
        if win >= 2:
            kernel = np.ones(win) / win
            mode = "wrap" if self.closed else "edge"
            padded = np.pad(k, (win, win), mode=mode)
            k = np.convolve(padded, kernel, mode="same")[win:-win]
        return k


def _band_quads(line: Centreline, lo_m: np.ndarray, hi_m: np.ndarray) -> np.ndarray:
    """Quads between lateral offsets lo < hi along consecutive samples, shape (N-1, 4, 2).

    Corners are ordered counter-clockwise seen from above, so the faces point up (MuJoCo culls
    back faces).
    """
    lo = line.offset_xy(lo_m)
    hi = line.offset_xy(hi_m)
    return np.stack([lo[:-1], lo[1:], hi[1:], hi[:-1]], axis=1)


def _cross_quads(x_m, y_m, heading_rad, along_m, lo_m, hi_m) -> np.ndarray:
    """One quad in a local frame at a track point: along ``along_m`` = (a0, a1), across (lo, hi)."""
    t = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    n = np.array([-t[1], t[0]])
    c = np.array([x_m, y_m])
    a0, a1 = along_m
    return np.stack(
        [c + a0 * t + lo_m * n, c + a1 * t + lo_m * n, c + a1 * t + hi_m * n, c + a0 * t + hi_m * n]
    )


def _mesh_xml(name: str, quads: np.ndarray, z_m: float) -> str:
    """MJCF ``<mesh>`` of flat quads (Q, 4, 2) at height ``z_m``."""
    q = np.asarray(quads, dtype=np.float64).reshape(-1, 4, 2)
    verts = np.concatenate([q.reshape(-1, 2), np.full((q.shape[0] * 4, 1), z_m)], axis=1)
    base = 4 * np.arange(q.shape[0])[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=1).reshape(-1, 3)
    v = " ".join(f"{c:.3f}" for c in verts.ravel())
    f = " ".join(str(i) for i in faces.ravel())
    # A flat mesh has no volume; "shell" inertia lets it compile (it never takes part in physics).
    return f'<mesh name="{name}" inertia="shell" vertex="{v}" face="{f}"/>'


def _kerb_quads(line: Centreline) -> tuple[np.ndarray, np.ndarray]:
    """Red and white kerb blocks just outside both edges where the track is curved."""
    fine = line.resample(min(KERB_STRIPE_M / 3.0, 0.5))
    curved = np.abs(fine.curvature_per_m()) > KERB_MIN_CURVATURE_PER_M
    seg_curved = curved[:-1] & curved[1:]
    stripe = (np.floor(0.5 * (fine.s_m[:-1] + fine.s_m[1:]) / KERB_STRIPE_M).astype(int) % 2) == 0
    wl, wr = fine.half_width_left_m, fine.half_width_right_m
    left = _band_quads(fine, wl, wl + KERB_WIDTH_M)
    right = _band_quads(fine, -wr - KERB_WIDTH_M, -wr)
    red = np.concatenate([left[seg_curved & stripe], right[seg_curved & stripe]])
    white = np.concatenate([left[seg_curved & ~stripe], right[seg_curved & ~stripe]])
    return red, white


def _chequer_quads(line: Centreline, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Black and white squares of a two-row chequered line across the road at sample ``i``."""
    wl, wr = line.half_width_left_m[i], line.half_width_right_m[i]
    n_cols = max(2, int(round((wl + wr) / CHEQUER_M)))
    edges = np.linspace(-wr, wl, n_cols + 1)
    black, white = [], []
    for row, along in enumerate(((-CHEQUER_M, 0.0), (0.0, CHEQUER_M))):
        for col in range(n_cols):
            q = _cross_quads(
                line.x_m[i], line.y_m[i], line.heading_rad[i], along, edges[col], edges[col + 1]
            )
            (black if (row + col) % 2 == 0 else white).append(q)
    return np.array(black), np.array(white)


# --------------------------------------------------------------------------------------------------
# MJCF
# --------------------------------------------------------------------------------------------------

# Car body, car frame as above. (type, size, pos, euler_deg, material)
_CAR_GEOMS = [
    # floor and plank
    ("box", (1.35, 0.72, 0.015), (-0.15, 0.0, 0.06), (0, 0, 0), "carbon"),
    # monocoque
    ("box", (1.10, 0.30, 0.21), (0.35, 0.0, 0.35), (0, 0, 0), "body"),
    # nose, dropping towards the front wing
    ("box", (0.78, 0.15, 0.10), (2.05, 0.0, 0.30), (0, 6, 0), "body"),
    # front wing: main plane, flap, endplates
    ("box", (0.22, 0.95, 0.02), (2.72, 0.0, 0.10), (0, 0, 0), "carbon"),
    ("box", (0.12, 0.88, 0.015), (2.60, 0.0, 0.17), (0, -15, 0), "stripe"),
    ("box", (0.30, 0.02, 0.09), (2.68, 0.95, 0.13), (0, 0, 0), "body"),
    ("box", (0.30, 0.02, 0.09), (2.68, -0.95, 0.13), (0, 0, 0), "body"),
    # sidepods with dark inlets
    ("box", (0.80, 0.22, 0.17), (-0.05, 0.52, 0.30), (0, 0, 0), "body"),
    ("box", (0.80, 0.22, 0.17), (-0.05, -0.52, 0.30), (0, 0, 0), "body"),
    ("box", (0.02, 0.17, 0.10), (0.76, 0.54, 0.33), (0, 0, 0), "carbon"),
    ("box", (0.02, 0.17, 0.10), (0.76, -0.54, 0.33), (0, 0, 0), "carbon"),
    # engine cover, airbox, shark fin, gearbox, diffuser
    ("box", (0.75, 0.24, 0.18), (-1.10, 0.0, 0.42), (0, -4, 0), "body"),
    ("box", (0.28, 0.13, 0.16), (-0.35, 0.0, 0.74), (0, 0, 0), "body"),
    ("box", (0.02, 0.10, 0.08), (-0.08, 0.0, 0.80), (0, 0, 0), "carbon"),
    ("box", (0.55, 0.01, 0.13), (-1.15, 0.0, 0.68), (0, 0, 0), "body"),
    ("box", (0.35, 0.12, 0.12), (-1.95, 0.0, 0.30), (0, 0, 0), "carbon"),
    ("box", (0.30, 0.52, 0.08), (-1.80, 0.0, 0.15), (0, -12, 0), "carbon"),
    # cockpit opening, driver's helmet
    ("box", (0.32, 0.22, 0.02), (0.40, 0.0, 0.56), (0, 0, 0), "carbon"),
    ("sphere", (0.13,), (0.28, 0.0, 0.68), (0, 0, 0), "helmet"),
    # rear wing: main plane, flap, endplates, pylon
    ("box", (0.20, 0.50, 0.025), (-2.35, 0.0, 0.82), (0, 8, 0), "body"),
    ("box", (0.12, 0.50, 0.02), (-2.32, 0.0, 0.93), (0, -10, 0), "stripe"),
    ("box", (0.32, 0.02, 0.28), (-2.33, 0.52, 0.74), (0, 0, 0), "carbon"),
    ("box", (0.32, 0.02, 0.28), (-2.33, -0.52, 0.74), (0, 0, 0), "carbon"),
    ("box", (0.06, 0.02, 0.22), (-2.20, 0.0, 0.58), (0, 0, 0), "carbon"),
    # white livery stripe over nose, tub, engine cover and sidepods
    ("box", (0.78, 0.06, 0.006), (2.04, 0.0, 0.402), (0, 6, 0), "stripe"),
    ("box", (0.20, 0.07, 0.006), (1.25, 0.0, 0.562), (0, 0, 0), "stripe"),
    ("box", (0.70, 0.06, 0.006), (-1.10, 0.0, 0.603), (0, -4, 0), "stripe"),
    ("box", (0.78, 0.04, 0.006), (-0.05, 0.62, 0.472), (0, 0, 0), "stripe"),
    ("box", (0.78, 0.04, 0.006), (-0.05, -0.62, 0.472), (0, 0, 0), "stripe"),
]

# Capsules (fromto, radius, material): halo and suspension arms.
_CAR_CAPSULES = [
    ((0.85, 0.0, 0.58), (0.62, 0.0, 0.86), 0.03, "carbon"),
    ((0.62, 0.0, 0.86), (0.15, 0.22, 0.80), 0.03, "carbon"),
    ((0.62, 0.0, 0.86), (0.15, -0.22, 0.80), 0.03, "carbon"),
    ((0.15, 0.22, 0.80), (0.05, 0.28, 0.58), 0.03, "carbon"),
    ((0.15, -0.22, 0.80), (0.05, -0.28, 0.58), 0.03, "carbon"),
]
for _side in (1.0, -1.0):
    for _ax, _x0 in ((FRONT_AXLE_M, 1.55), (-REAR_AXLE_M, -1.05)):
        _CAR_CAPSULES.append(
            ((_x0, 0.28 * _side, 0.45), (_ax, 0.65 * _side, 0.40), 0.022, "carbon")
        )
        _CAR_CAPSULES.append(
            ((_x0 - 0.25, 0.28 * _side, 0.18), (_ax, 0.65 * _side, 0.26), 0.022, "carbon")
        )
del _side, _ax, _x0


def _fmt(v) -> str:
    return " ".join(f"{c:g}" for c in v)


def _wheel_xml(name: str, x_m: float, y_m: float, width_m: float, steered: bool) -> str:
    # Cylinder axis is local z; euler 90 about x turns it along the car's y (the axle).
    joint = f'<joint name="steer_{name}" type="hinge" axis="0 0 1"/>' if steered else ""
    hw = 0.5 * width_m
    return (
        f'<body name="wheel_{name}" pos="{x_m:g} {y_m:g} {WHEEL_RADIUS_M:g}">{joint}'
        f'<geom type="cylinder" size="{WHEEL_RADIUS_M:g} {hw:g}" euler="90 0 0" material="tyre"/>'
        f'<geom type="cylinder" size="{0.22:g} {hw + 0.004:g}" euler="90 0 0" material="rim"/>'
        f'<geom type="cylinder" size="{0.07:g} {hw + 0.008:g}" euler="90 0 0" material="body"/>'
        "</body>"
    )


def _car_xml() -> str:
    parts = ['<body name="car" mocap="true">']
    for kind, size, pos, euler, mat in _CAR_GEOMS:
        parts.append(
            f'<geom type="{kind}" size="{_fmt(size)}" pos="{_fmt(pos)}" '
            f'euler="{_fmt(euler)}" material="{mat}"/>'
        )
    for a, b, r, mat in _CAR_CAPSULES:
        parts.append(
            f'<geom type="capsule" fromto="{_fmt(a)} {_fmt(b)}" size="{r:g}" material="{mat}"/>'
        )
    ty = 0.5 * TRACK_WIDTH_M
    parts.append(_wheel_xml("fl", FRONT_AXLE_M, ty, FRONT_TYRE_WIDTH_M, True))
    parts.append(_wheel_xml("fr", FRONT_AXLE_M, -ty, FRONT_TYRE_WIDTH_M, True))
    parts.append(_wheel_xml("rl", -REAR_AXLE_M, ty, REAR_TYRE_WIDTH_M, False))
    parts.append(_wheel_xml("rr", -REAR_AXLE_M, -ty, REAR_TYRE_WIDTH_M, False))
    # Blob shadow instead of MuJoCo's shadow map: the map costs 2-3x the frame time in software
    # GL and shows acne on a scene this large. Two nested translucent sheets give a soft edge.
    for hx, hy, z, a in ((2.65, 1.08, 0.055, 0.16), (2.35, 0.88, 0.056, 0.22)):
        parts.append(
            f'<geom type="ellipsoid" size="{hx:g} {hy:g} 0.0005" pos="0.15 0 {z:g}" '
            f'rgba="0 0 0 {a:g}"/>'
        )
    parts.append("</body>")
    return "\n".join(parts)


def _track_meshes(line: Centreline) -> list[tuple[str, np.ndarray, float, str]]:
    """``(name, quads, height [m], material)`` of the road, its edge lines, the kerbs and the
    start (and, on an open track, finish) chequers; empty ones left out."""
    wl, wr = line.half_width_left_m, line.half_width_right_m
    road = _band_quads(line, -wr, wl)
    edge_lines = np.concatenate(
        [
            _band_quads(line, wl - EDGE_LINE_WIDTH_M, wl),
            _band_quads(line, -wr, -wr + EDGE_LINE_WIDTH_M),
        ]
    )
    kerb_red, kerb_white = _kerb_quads(line)
    chq_black, chq_white = _chequer_quads(line, 0)
    if not line.closed:
        b, w = _chequer_quads(line, len(line.s_m) - 1)
        chq_black, chq_white = np.concatenate([chq_black, b]), np.concatenate([chq_white, w])

    meshes = [
        ("road", road, ROAD_Z_M, "asphalt"),
        ("edge_lines", edge_lines, LINE_Z_M, "paint"),
        ("kerb_red", kerb_red, LINE_Z_M, "kerb_red"),
        ("kerb_white", kerb_white, LINE_Z_M, "paint"),
        ("start_black", chq_black, START_Z_M, "chequer_black"),
        ("start_white", chq_white, START_Z_M, "paint"),
    ]
    return [m for m in meshes if len(m[1])]


def scene_xml(line: Centreline, width: int, height: int) -> str:
    """The MJCF of the scene: ground, track, lights and the car (a mocap body)."""
    wl, wr = line.half_width_left_m, line.half_width_right_m
    meshes = _track_meshes(line)
    pts = np.concatenate([line.offset_xy(wl + KERB_WIDTH_M), line.offset_xy(-wr - KERB_WIDTH_M)])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) + GROUND_MARGIN_M

    e = _EXTENT_M
    asset = "\n".join(_mesh_xml(name, q, z) for name, q, z, _ in meshes)
    geoms = "\n".join(
        f'<geom name="{name}" type="mesh" mesh="{name}" material="{mat}"/>'
        for name, _, _, mat in meshes
    )
    return f"""
<mujoco model="f1lap_scene">
  <compiler angle="degree"/>
  <statistic extent="{e:g}" center="0 0 0"/>
  <visual>
    <global offwidth="{width}" offheight="{height}" fovy="45"/>
    <quality offsamples="4"/>
    <map znear="{_NEAR_CLIP_M / e:g}" zfar="{_FAR_CLIP_M / e:g}" fogstart="{_FOG_START_M / e:g}"
         fogend="{_FOG_END_M / e:g}" haze="0.25"/>
    <headlight ambient="0.38 0.38 0.40" diffuse="0.30 0.30 0.30" specular="0.05 0.05 0.05"/>
    <rgba fog="0.72 0.80 0.88 1" haze="0.80 0.86 0.92 1"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0" density="100"/>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.30 0.52 0.82"
             rgb2="0.85 0.90 0.95" width="512" height="3072"/>
    <texture name="grass" type="2d" builtin="checker" rgb1="0.24 0.48 0.16" rgb2="0.28 0.54 0.19"
             mark="random" random="0.08" markrgb="0.20 0.40 0.13" width="512" height="512"/>
    <!-- one checker repeat per 20 m: 10 m mown squares that make speed visible -->
    <material name="grass" texture="grass" texrepeat="{half[0] / 10.0:.1f} {half[1] / 10.0:.1f}"
              specular="0" shininess="0" reflectance="0"/>
    <material name="asphalt" rgba="0.23 0.23 0.25 1" specular="0.05" shininess="0.1"/>
    <material name="paint" rgba="0.95 0.95 0.95 1" specular="0.1"/>
    <material name="kerb_red" rgba="0.85 0.08 0.08 1" specular="0.1"/>
    <material name="chequer_black" rgba="0.03 0.03 0.03 1"/>
    <material name="body" rgba="0.80 0.04 0.05 1" specular="0.6" shininess="0.7"/>
    <material name="stripe" rgba="0.97 0.97 0.97 1" specular="0.5" shininess="0.6"/>
    <material name="carbon" rgba="0.07 0.07 0.08 1" specular="0.3" shininess="0.4"/>
    <material name="tyre" rgba="0.04 0.04 0.04 1" specular="0.05" shininess="0.1"/>
    <material name="rim" rgba="0.55 0.56 0.60 1" specular="0.6" shininess="0.8"/>
    <material name="helmet" rgba="0.98 0.82 0.10 1" specular="0.6" shininess="0.8"/>
{asset}
  </asset>
  <worldbody>
    <light name="sun" type="directional" pos="0 0 100" dir="-0.25 -0.2 -1" castshadow="false"
           diffuse="0.72 0.70 0.66" specular="0.3 0.3 0.3"/>
    <light name="fill" type="directional" pos="0 0 100" dir="0.3 0.5 -1" castshadow="false"
           diffuse="0.20 0.20 0.22" specular="0 0 0"/>
    <geom name="ground" type="plane" size="{half[0]:.1f} {half[1]:.1f} 50"
          pos="{centre[0]:.3f} {centre[1]:.3f} 0" material="grass"/>
{geoms}
{_car_xml()}
  </worldbody>
</mujoco>
"""
