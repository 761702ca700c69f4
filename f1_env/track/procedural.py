"""Procedural circuits of F1 character: :func:`random_track`
(``f1_env.track.builtin.random_track``).

A circuit is drawn from its seed in four steps (docs/tracks.md#procedural-circuits):

1. **A star-shaped polygon**: 9-16 vertices at angles spaced by gamma-distributed gaps
   around a centre, each at its own distance from it. Vertices sorted by angle make a simple
   counter-clockwise polygon; its exterior angles sum to exactly 2 pi. A vertex nearer the
   centre than its neighbours turns right.
2. **A corner at every vertex**: the polygon's turn at the vertex, taken on an arc of radius
   R between two clothoid ramps (a row of :meth:`Track.from_corners`' corner table). The
   sharper the turn, the tighter the radius drawn: hairpins of 15-30 m for turns over
   120 deg, sweepers of 200-400 m for kinks under 15 deg. A corner's ramps and arc turn
   exactly the vertex's angle, so the heading closes by construction.
3. **Chicanes**: a straight longer than 350 m may get a left-right (or right-left) pair of
   tight corners that cancel in heading.
4. **Closure**: lengthening a straight of heading psi moves the rest of the lap rigidly by
   (cos psi, sin psi) per metre, so the end-point gap is closed exactly by solving a 2 x 2
   linear system for the lengths of the two straights whose headings are most nearly
   perpendicular.

A draw is kept when the circuit is 3-7 km long, its straights are 40 m to 1.2 km, and no two
parts of the road come within :data:`CLEARANCE_M` of each other (edges included) unless
they are neighbours along it; otherwise the next draw from the same generator is tried.
Everything comes from ``numpy.random.default_rng(seed)``, so a seed gives the same circuit
on every machine.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from f1_env.track.curvature import corner_segments
from f1_env.track.geometry import Track

LENGTH_RANGE_M = (3000.0, 7000.0)
RADIUS_RANGE_M = (15.0, 400.0)
MAX_STRAIGHT_M = 1200.0
MIN_STRAIGHT_M = 40.0
HALF_WIDTH_RANGE_M = (5.0, 8.0)
# widths="varying": each side's half width wanders along the lap within this range [m]
VARYING_WIDTH_RANGE_M = (3.5, 8.0)
WIDTH_STYLES = ("uniform", "varying")
CLEARANCE_M = 10.0  # least gap between the edges of two parts of the road that are not neighbours
MAX_DRAWS = 500
MIN_TURN_DEG = 4.0  # the gentlest corner: 28 m of a 400 m arc

# Radius band [m] for the turn angle of a corner [deg]: the sharper, the tighter.
_RADIUS_BANDS = (
    (120.0, 15.0, 30.0),
    (80.0, 20.0, 60.0),
    (40.0, 40.0, 150.0),
    (15.0, 80.0, 300.0),
    (0.0, 200.0, 400.0),
)


class _Reject(Exception):
    """This draw does not make a valid circuit; draw again."""


def _radius_for(turn_rad: float, rng) -> float:
    deg = math.degrees(abs(turn_rad))
    for low_deg, r_lo, r_hi in _RADIUS_BANDS:
        if deg >= low_deg:
            return float(np.exp(rng.uniform(math.log(r_lo), math.log(r_hi))))
    raise AssertionError("unreachable")


def _tangent_m(radius: float, ramp: float, turn: float) -> float:
    """Distance from the polygon vertex to where the corner starts, along each edge (the
    arc's tangent length, with the clothoid's shift and half its length)."""
    shift = ramp * ramp / (24.0 * radius)
    return (radius + shift) * math.tan(abs(turn) / 2.0) + ramp / 2.0


def _corner(turn: float, radius: float, rng) -> dict:
    ramp = min(rng.uniform(15.0, 50.0), 0.5 * radius * abs(turn))
    arc = radius * abs(turn) - ramp
    return dict(
        turn=turn, radius=radius, ramp=ramp, arc=arc, tangent=_tangent_m(radius, ramp, turn)
    )


def _polygon(rng):
    n = int(rng.integers(9, 17))
    centre_r = rng.uniform(650.0, 1250.0)
    gaps = rng.gamma(2.0, size=n)  # uneven spacing: some long edges (straights), some short
    angles = 2 * np.pi * np.cumsum(gaps) / gaps.sum()
    radii = centre_r * rng.uniform(0.4, 1.0, n)
    pts = np.stack([radii * np.cos(angles), radii * np.sin(angles)], 1)
    edges = np.roll(pts, -1, 0) - pts  # edge i: vertex i -> i+1
    heading = np.arctan2(edges[:, 1], edges[:, 0])
    turn = np.angle(np.exp(1j * (heading - np.roll(heading, 1))))  # at vertex i, in (-pi, pi]
    return np.linalg.norm(edges, axis=1), heading, turn


def _layout(rng) -> list[tuple[str, dict]]:
    """Segments ("straight", {length}) and ("corner", {...}) from the start, which lies in
    the middle of the longest straight."""
    lengths, heading, turns = _polygon(rng)
    if not math.isclose(float(np.sum(turns)), 2 * math.pi, abs_tol=1e-9):
        raise _Reject  # not counter-clockwise once around (cannot happen for a star polygon)
    if np.min(np.abs(turns)) < math.radians(MIN_TURN_DEG):
        raise _Reject  # a kink of a degree or two is no corner
    corners = [_corner(t, _radius_for(t, rng), rng) for t in turns]
    n = len(corners)
    straights = []
    for i in range(n):  # edge i runs from corner i to corner i+1
        a, b = corners[i], corners[(i + 1) % n]
        room = lengths[i] - MIN_STRAIGHT_M
        for _ in range(20):  # tighten the two corners until they fit on the edge
            if a["tangent"] + b["tangent"] <= room:
                break
            for c in (a, b):
                c.update(_corner(c["turn"], max(RADIUS_RANGE_M[0], 0.8 * c["radius"]), rng))
        else:
            raise _Reject
        if a["tangent"] + b["tangent"] > room:
            raise _Reject
    for i in range(n):
        a, b = corners[i], corners[(i + 1) % n]
        straights.append(lengths[i] - a["tangent"] - b["tangent"])
    segments: list[tuple[str, dict]] = []
    for i in range(n):
        segments.append(("corner", corners[i]))
        segments.extend(_straight_with_chicane(straights[i], rng))
    # Start in the middle of the longest straight: split it and rotate the list.
    k = max(
        (i for i, (kind, _) in enumerate(segments) if kind == "straight"),
        key=lambda i: segments[i][1]["length"],
    )
    half = segments[k][1]["length"] / 2.0
    return (
        [("straight", {"length": half})]
        + segments[k + 1 :]
        + segments[:k]
        + [("straight", {"length": half})]
    )


def _straight_with_chicane(length: float, rng) -> list[tuple[str, dict]]:
    if length < 350.0 or rng.uniform() > 0.35:
        return [("straight", {"length": length})]
    turn = math.radians(rng.uniform(25.0, 50.0)) * rng.choice([-1.0, 1.0])
    first = _corner(turn, rng.uniform(20.0, 50.0), rng)
    second = _corner(-turn, rng.uniform(20.0, 50.0), rng)
    middle = rng.uniform(0.0, 20.0)
    span = first["arc"] + 2 * first["ramp"] + middle + second["arc"] + 2 * second["ramp"]
    # The S moves the road sideways; its length along the straight is shorter than ``span``.
    along = span * math.cos(abs(turn) / 2.0)
    before = rng.uniform(0.3, 0.7) * (length - along)
    after = length - along - before
    if min(before, after) < MIN_STRAIGHT_M:
        return [("straight", {"length": length})]
    return [
        ("straight", {"length": before}),
        ("corner", first),
        ("straight", {"length": middle, "chicane": True}),
        ("corner", second),
        ("straight", {"length": after}),
    ]


def _corner_table(segments) -> tuple[list[tuple[float, ...]], float]:
    rows, s = [], 0.0
    for kind, seg in segments:
        if kind == "straight":
            s += seg["length"]
            continue
        r = math.copysign(seg["radius"], seg["turn"])
        rows.append(
            (s, s + seg["ramp"], s + seg["ramp"] + seg["arc"], s + 2 * seg["ramp"] + seg["arc"], r)
        )
        s += 2 * seg["ramp"] + seg["arc"]
    return rows, s


def _close(segments) -> list[tuple[str, dict]]:
    """Lengthen two straights so that the centreline ends where it starts (exactly, since
    the rest of the lap moves rigidly with a straight's length)."""
    rows, length = _corner_table(segments)
    curv = corner_segments(rows, length)
    x, y = curv.positions(np.array([0.0, length]))
    gap = np.array([x[-1] - x[0], y[-1] - y[0]])
    heads = []  # (index, heading) of straights long enough to give or take length
    s = 0.0
    for i, (kind, seg) in enumerate(segments):
        if kind == "straight" and seg["length"] >= 150.0:
            heads.append((i, float(curv.heading(np.array([s + 0.5 * seg["length"]]))[0])))
        s += seg["length"] if kind == "straight" else 2 * seg["ramp"] + seg["arc"]
    if len(heads) < 2:
        raise _Reject
    (i, hi), (j, hj) = max(
        ((a, b) for a in heads for b in heads if a[0] < b[0]),
        key=lambda p: abs(math.sin(p[0][1] - p[1][1])),
    )
    m = np.array([[math.cos(hi), math.cos(hj)], [math.sin(hi), math.sin(hj)]])
    if abs(np.linalg.det(m)) < 0.5:
        raise _Reject
    di, dj = np.linalg.solve(m, -gap)
    out = [(kind, dict(seg)) for kind, seg in segments]
    out[i][1]["length"] += di
    out[j][1]["length"] += dj
    if min(out[i][1]["length"], out[j][1]["length"]) < MIN_STRAIGHT_M:
        raise _Reject
    return out


def varying_half_widths(s_m: np.ndarray, length_m: float, rng) -> np.ndarray:
    """One side's half width [m] on the grid ``s_m`` of a closed lap of ``length_m``: a base
    width plus three sinusoids whose periods divide the lap (so the width is smooth across the
    start line), wavelengths 250 m to half the lap, clipped to :data:`VARYING_WIDTH_RANGE_M`."""
    lo, hi = VARYING_WIDTH_RANGE_M
    width = np.full(s_m.shape, rng.uniform(lo + 0.5, hi - 1.0))
    for _ in range(3):
        cycles = int(rng.integers(2, max(3, int(length_m // 250.0)) + 1))
        amplitude = rng.uniform(0.2, 1.0)
        phase = rng.uniform(0.0, 2.0 * np.pi)
        width += amplitude * np.sin(2.0 * np.pi * cycles * s_m / length_m + phase)
    return np.clip(width, lo, hi)


def _check_circuit(track: Track, straights: list[float]) -> None:
    from scipy.spatial import cKDTree

    lo, hi = LENGTH_RANGE_M
    if not lo <= track.length_m <= hi:
        raise _Reject
    if max(straights) > MAX_STRAIGHT_M or min(straights) < MIN_STRAIGHT_M - 1e-6:
        raise _Reject
    w = float(max(np.max(track.half_width_left_m), np.max(track.half_width_right_m)))
    reach = 2 * w + CLEARANCE_M  # two centrelines nearer than this: their edges are too close
    pts = np.stack([track.x_m[:-1], track.y_m[:-1]], 1)
    pairs = cKDTree(pts).query_pairs(reach, output_type="ndarray")
    sep = np.abs(track.s_m[pairs[:, 0]] - track.s_m[pairs[:, 1]])
    sep = np.minimum(sep, track.length_m - sep)
    # Points of one bend nearer than ``reach`` are at most a half circle apart along the road.
    if np.any(sep > 0.5 * math.pi * reach + 1.0):
        raise _Reject


def random_track(
    seed: int,
    *,
    name: str | None = None,
    ds_m: float = 1.0,
    half_width_m: float | None = None,
    n_points: int | None = None,
    widths: str = "uniform",
) -> Track:
    """A closed, simple circuit of F1 character drawn from ``seed`` (an integer >= 0).

    3-7 km long, corners from 15 m hairpins to 400 m sweepers, straights up to 1.2 km,
    chicanes, a half width of 5-8 m (drawn, or ``half_width_m``). The same seed gives the
    same circuit. ``name`` defaults to ``"random_<seed>"``; ``ds_m`` is the grid spacing as in
    :meth:`Track.from_corners`, or ``n_points`` (>= 1000) sets the number of grid points
    instead (for a set of tracks on grids of one size, :func:`f1_env.envs.core.make_params_set`).

    ``widths="varying"`` gives the road the widths of a real circuit instead of one half width
    for the whole lap: each side's half width wanders smoothly along the lap within 3.5-8 m,
    the two sides independently (:func:`varying_half_widths`). The layout is the seed's
    uniform-width layout unless the wider edges make it fail the clearance check.
    """
    try:
        if isinstance(seed, (bool, np.bool_)):
            raise TypeError
        seed = operator.index(seed)
    except TypeError:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}") from None
    if seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed}")
    if half_width_m is not None and not (
        isinstance(half_width_m, (int, float))
        and HALF_WIDTH_RANGE_M[0] / 2 <= half_width_m <= 2 * HALF_WIDTH_RANGE_M[1]
    ):
        raise ValueError(
            f"half_width_m = {half_width_m!r}: a number in "
            f"[{HALF_WIDTH_RANGE_M[0] / 2}, {2 * HALF_WIDTH_RANGE_M[1]}] m"
        )
    if n_points is not None and not (isinstance(n_points, int) and n_points >= 1000):
        raise ValueError(f"n_points = {n_points!r}: an integer >= 1000")
    if widths not in WIDTH_STYLES:
        raise ValueError(f"widths = {widths!r}: one of {', '.join(WIDTH_STYLES)}")
    if widths == "varying" and half_width_m is not None:
        raise ValueError("half_width_m sets one width for the whole lap: not with widths='varying'")
    rng = np.random.default_rng(seed)
    for draw in range(MAX_DRAWS):
        width = rng.uniform(*HALF_WIDTH_RANGE_M) if half_width_m is None else half_width_m
        try:
            segments = _close(_layout(rng))
            rows, length = _corner_table(segments)
            step = ds_m if n_points is None else length / (n_points - 1)
            sides = {}
            if widths == "varying":
                count = int(round(length / step)) + 1
                s_m = np.linspace(0.0, length, count)
                side_rng = np.random.default_rng([seed, draw])  # the layout's stream is untouched
                sides = dict(
                    half_width_left_m=varying_half_widths(s_m, length, side_rng),
                    half_width_right_m=varying_half_widths(s_m, length, side_rng),
                )
            track = Track.from_corners(
                rows, length, width, True, name=name or f"random_{seed}", ds_m=step, **sides
            )
            straights = [
                seg["length"]
                for kind, seg in segments
                if kind == "straight" and not seg.get("chicane")
            ]
            # The start splits one straight in two: judge it whole.
            straights = [straights[0] + straights[-1]] + straights[1:-1]
            _check_circuit(track, straights)
            return track
        except _Reject:
            continue
    raise RuntimeError(f"seed {seed}: no valid circuit in {MAX_DRAWS} draws")
