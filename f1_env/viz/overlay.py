"""The 2-D overlays of a rendered frame (Pillow): the track minimap with the trail driven so
far, and the box of lap time, speed and gear."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from f1_env.viz.scene import Centreline

TRAIL_COLOUR = (255, 200, 0, 255)
CAR_COLOUR = (230, 20, 20, 255)


def font(size_px: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1: fixed-size bitmap font only
        return ImageFont.load_default()


class Minimap:
    """Top-down track map for a frame corner; the outline is drawn once, trail and car per frame."""

    def __init__(self, line: Centreline, frame_w: int, frame_h: int):
        pad = max(6, frame_w // 80)
        max_w, max_h = int(0.30 * frame_w), int(0.32 * frame_h)
        xy = np.stack([line.x_m, line.y_m], axis=1)
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        span = np.maximum(hi - lo, 1.0)
        self.scale_px_per_m = min((max_w - 2 * pad) / span[0], (max_h - 2 * pad) / span[1])
        self.size = (
            int(math.ceil(span[0] * self.scale_px_per_m)) + 2 * pad,
            int(math.ceil(span[1] * self.scale_px_per_m)) + 2 * pad,
        )
        self._pad, self._lo, self._hi = pad, lo, hi
        self.dot_r_px = max(3, frame_w // 128)
        self.trail_w_px = max(2, frame_w // 200)

        img = Image.new("RGBA", self.size, (0, 0, 0, 0))
        d = ImageDraw.Draw(img)
        d.rounded_rectangle(
            [0, 0, self.size[0] - 1, self.size[1] - 1], radius=pad, fill=(10, 12, 16, 150)
        )
        pts = self.to_px(xy)
        road_px = float(np.mean(line.half_width_left_m + line.half_width_right_m))
        road_px = max(3, int(round(road_px * self.scale_px_per_m)))
        d.line(pts, fill=(235, 235, 235, 255), width=road_px + 2, joint="curve")
        d.line(pts, fill=(90, 92, 98, 255), width=road_px, joint="curve")
        # Start/finish tick across the road.
        h0 = line.heading_rad[0]
        n = np.array([-math.sin(h0), math.cos(h0)])
        tick = np.array(
            [
                xy[0] + 0.5 * n * (road_px + 6) / self.scale_px_per_m,
                xy[0] - 0.5 * n * (road_px + 6) / self.scale_px_per_m,
            ]
        )
        d.line(self.to_px(tick), fill=(255, 255, 255, 255), width=2)
        self._base = img

    def to_px(self, xy: np.ndarray) -> list[tuple[float, float]]:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u = self._pad + (xy[:, 0] - self._lo[0]) * self.scale_px_per_m
        v = self._pad + (self._hi[1] - xy[:, 1]) * self.scale_px_per_m  # image rows grow downward
        return list(zip(u.tolist(), v.tolist()))

    def draw(self, trail_xy: np.ndarray | None, car_xy: tuple[float, float]) -> Image.Image:
        img = self._base.copy()
        d = ImageDraw.Draw(img)
        if trail_xy is not None and len(trail_xy) >= 2:
            # Sub-pixel segments (a 20 Hz trail on a km-sized map) draw as a dotted line in Pillow;
            # keep one point per pixel.
            px = np.rint(np.asarray(self.to_px(trail_xy)))
            keep = np.ones(len(px), dtype=bool)
            keep[1:] = np.any(px[1:] != px[:-1], axis=1)
            pts = [tuple(p) for p in px[keep].tolist()]
            if len(pts) >= 2:
                d.line(pts, fill=TRAIL_COLOUR, width=self.trail_w_px, joint="curve")
        ((u, v),) = self.to_px(np.asarray(car_xy))
        r = self.dot_r_px
        d.ellipse(
            [u - r, v - r, u + r, v + r],
            fill=CAR_COLOUR,
            outline=(255, 255, 255, 255),
            width=1,
        )
        return img


def text_box(lines: Mapping[str, str], font, pad: int) -> Image.Image:
    """Semi-transparent box with 'key  value' rows, keys left- and values right-aligned."""
    probe = ImageDraw.Draw(Image.new("RGBA", (1, 1)))
    keys = [str(k) for k in lines]
    vals = [str(v) for v in lines.values()]
    kw = max(probe.textlength(k, font=font) for k in keys)
    vw = max(probe.textlength(v, font=font) for v in vals)
    asc, desc = font.getmetrics()
    row_h = asc + desc + pad // 2
    gap = 2 * pad
    w = int(math.ceil(kw + gap + vw)) + 2 * pad
    h = row_h * len(keys) + 2 * pad - pad // 2
    img = Image.new("RGBA", (w, h), (0, 0, 0, 0))
    d = ImageDraw.Draw(img)
    d.rounded_rectangle([0, 0, w - 1, h - 1], radius=pad, fill=(10, 12, 16, 160))
    for i, (k, v) in enumerate(zip(keys, vals)):
        y = pad + i * row_h
        d.text((pad, y), k, font=font, fill=(190, 195, 205, 255))
        d.text((w - pad - d.textlength(v, font=font), y), v, font=font, fill=(255, 255, 255, 255))
    return img
