"""A small anti-aliased raster canvas for the preview pictures: round-capped lines, discs, text, PNG.

The preview draws tens of thousands of short round-capped lines and leaf marks; matplotlib took
about a second for that (and half a second more to import). This canvas does the same drawing in
compiled loops (numba, cached) over a float RGB image, in the figure's own units (inches, points,
the pixels of ``dpi``), so the picture keeps matplotlib's layout and look:

* a **batch of lines** of one colour is one shape, as matplotlib's compound path: the coverages
  of its lines add up in each pixel (at most 1: a pixel's anti-aliased edges from two thin lines
  add, as in Agg's scanline fill), then the batch is blended once with its alpha (overlapping
  lines of one batch do not darken each other beyond full cover);
* **discs** (scatter marks) are blended one by one (overlapping marks darken, as scatter's do);
* coverage is the anti-aliased distance to the line's centre segment, ``clamp(r + 1/2 - d)``, with
  lines thinner than a pixel drawn one pixel wide at their width's share of the colour;
* **text** is drawn with Pillow in DejaVu Sans (matplotlib's default font, read from its data
  folder without importing matplotlib; Pillow's own font when it is missing).

Coordinates: an :class:`Axes` maps data coordinates to pixels inside a box of the figure (box in
figure fractions, bottom-left origin, as ``Figure.add_axes``), with an equal aspect when asked
(the box shrinks about its centre, as matplotlib's ``adjustable="box"``). Pixel ``(col, row)``
covers ``[col, col + 1) x [row, row + 1)`` with rows from the top.
"""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

__all__ = ["Canvas", "Axes", "rgb", "viridis", "nice_ticks"]

# viridis at 33 evenly spaced points (matplotlib's table, 8-bit); between them linear interpolation.
_VIRIDIS_HEX = ("440154,470d60,48186a,482374,472d7b,453781,424086,3e4989,3b528b,375b8d,33638d,2f6b8e,2c728e,"
                "297a8e,26828e,23898e,21918c,1f988b,1fa088,22a785,28ae80,32b67a,3fbc73,4ec36b,5ec962,70cf57,"
                "84d44b,98d83e,addc30,c2df23,d8e219,ece51b,fde725")
_VIRIDIS = np.array([[int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)] for h in _VIRIDIS_HEX.split(",")])


def rgb(color) -> np.ndarray:
    """An RGB triple in [0, 1] from ``"#rrggbb"`` or a sequence of 3 (or 4) numbers in [0, 1]."""
    if isinstance(color, str):
        h = color.lstrip("#")
        if len(h) != 6:
            raise ValueError(f"colour must be '#rrggbb', got {color!r}")
        return np.array([int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)])
    c = np.asarray(color, dtype=float).reshape(-1)
    if c.shape[0] not in (3, 4):
        raise ValueError(f"colour must have 3 or 4 components, got {color!r}")
    return c[:3].copy()


def viridis(x) -> np.ndarray:
    """viridis colours, shape ``x.shape + (3,)``, of values in [0, 1] (clipped)."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0) * (_VIRIDIS.shape[0] - 1)
    i = np.minimum(np.floor(x).astype(int), _VIRIDIS.shape[0] - 2)
    f = (x - i)[..., None]
    return _VIRIDIS[i] * (1.0 - f) + _VIRIDIS[i + 1] * f


def nice_ticks(lo: float, hi: float, max_ticks: int) -> np.ndarray:
    """Ticks at a step of 1, 2, 2.5 or 5 times a power of ten, at most ``max_ticks`` intervals over [lo, hi]
    (matplotlib's default locator's steps)."""
    span = hi - lo
    if not (span > 0 and math.isfinite(span)):
        return np.array([lo])
    raw = span / max(1, int(max_ticks))
    base = 10.0 ** math.floor(math.log10(raw))
    step = next(m * base for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * base >= raw * (1 - 1e-9))
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return np.arange(first, last + 1) * step


def tick_labels(ticks: np.ndarray) -> list[str]:
    """Labels with the decimals the step needs (``0.0, 0.5, ...``; ``0, 1, ...``)."""
    if ticks.size < 2:
        return [f"{t:g}" for t in ticks]
    step = float(np.min(np.diff(ticks)))
    decimals = 0
    while decimals < 6 and abs(round(step, decimals) - step) > 1e-9 * max(1.0, abs(step)):
        decimals += 1
    return [f"{t + 0.0:.{decimals}f}" for t in ticks]


# -- compiled loops --------------------------------------------------------------------------------


@njit(cache=True)
def _cover_lines(cover, ax, ay, bx, by, half, share, add, x0, y0, x1, y1):
    """Coverage of round-capped lines a->b of half-width ``half`` [px] into ``cover``: added (at most 1) or the largest."""
    for k in range(ax.shape[0]):
        r = half[k]
        s = share[k]
        lo_x = max(x0, int(math.floor(min(ax[k], bx[k]) - r - 1.0)))
        hi_x = min(x1, int(math.ceil(max(ax[k], bx[k]) + r + 1.0)))
        lo_y = max(y0, int(math.floor(min(ay[k], by[k]) - r - 1.0)))
        hi_y = min(y1, int(math.ceil(max(ay[k], by[k]) + r + 1.0)))
        dx = bx[k] - ax[k]
        dy = by[k] - ay[k]
        ll = dx * dx + dy * dy
        for row in range(lo_y, hi_y):
            py = row + 0.5 - ay[k]
            for col in range(lo_x, hi_x):
                px = col + 0.5 - ax[k]
                t = 0.0
                if ll > 0.0:
                    t = (px * dx + py * dy) / ll
                    if t < 0.0:
                        t = 0.0
                    elif t > 1.0:
                        t = 1.0
                ex = px - t * dx
                ey = py - t * dy
                c = r + 0.5 - math.sqrt(ex * ex + ey * ey)
                if c <= 0.0:
                    continue
                if c > 1.0:
                    c = 1.0
                c *= s
                if add:
                    c += cover[row, col]
                    cover[row, col] = c if c < 1.0 else 1.0
                elif c > cover[row, col]:
                    cover[row, col] = c


@njit(cache=True)
def _cover_discs(cover, cx, cy, half, share, alpha, x0, y0, x1, y1):
    """Blend discs one by one into ``cover`` (``1 - (1 - cover)(1 - alpha c)``: overlapping marks darken)."""
    for k in range(cx.shape[0]):
        r = half[k]
        lo_x = max(x0, int(math.floor(cx[k] - r - 1.0)))
        hi_x = min(x1, int(math.ceil(cx[k] + r + 1.0)))
        lo_y = max(y0, int(math.floor(cy[k] - r - 1.0)))
        hi_y = min(y1, int(math.ceil(cy[k] + r + 1.0)))
        for row in range(lo_y, hi_y):
            ey = row + 0.5 - cy[k]
            for col in range(lo_x, hi_x):
                ex = col + 0.5 - cx[k]
                c = r + 0.5 - math.sqrt(ex * ex + ey * ey)
                if c <= 0.0:
                    continue
                if c > 1.0:
                    c = 1.0
                cover[row, col] = 1.0 - (1.0 - cover[row, col]) * (1.0 - alpha * c * share[k])


@njit(cache=True)
def _blend_cover(pixels, cover, red, green, blue, alpha, x0, y0, x1, y1):
    """Blend a colour into ``pixels`` by ``alpha * cover`` over a box, and clear ``cover`` there."""
    for row in range(y0, y1):
        for col in range(x0, x1):
            c = cover[row, col]
            if c <= 0.0:
                continue
            a = alpha * c
            pixels[row, col, 0] += (red - pixels[row, col, 0]) * a
            pixels[row, col, 1] += (green - pixels[row, col, 1]) * a
            pixels[row, col, 2] += (blue - pixels[row, col, 2]) * a
            cover[row, col] = 0.0


# -- the canvas ------------------------------------------------------------------------------------


@lru_cache(maxsize=None)
def _font_path() -> str | None:
    spec = importlib.util.find_spec("matplotlib")  # finds the package without importing it
    if spec is None or not spec.submodule_search_locations:
        return None
    path = os.path.join(list(spec.submodule_search_locations)[0], "mpl-data", "fonts", "ttf", "DejaVuSans.ttf")
    return path if os.path.isfile(path) else None


@lru_cache(maxsize=None)
def _font(size_px: float):
    from PIL import ImageFont

    path = _font_path()
    if path is not None:
        try:
            return ImageFont.truetype(path, size_px)
        except OSError:
            pass
    return ImageFont.load_default(size=size_px)


def _widths(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(drawn half-width, colour share): a line thinner than a pixel is drawn a pixel wide at its share."""
    half = np.asarray(half, dtype=np.float64)
    return np.maximum(half, 0.5), np.minimum(1.0, 2.0 * half)


@dataclass
class Axes:
    """A data-to-pixel map inside a box of a :class:`Canvas` (see the module docstring)."""

    canvas: "Canvas"
    x0: float  # pixel box: left, bottom (from the figure's bottom), width, height
    y0: float
    w: float
    h: float
    xlim: tuple[float, float]
    ylim: tuple[float, float]

    @property
    def px_per_unit(self) -> tuple[float, float]:
        return self.w / (self.xlim[1] - self.xlim[0]), self.h / (self.ylim[1] - self.ylim[0])

    @property
    def pt_per_unit(self) -> float:
        """Points per data unit along x (equal-aspect axes: the same along y)."""
        return self.px_per_unit[0] * 72.0 / self.canvas.dpi

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """Pixel coordinates (col, row from the top), shape (..., 2), of data points (..., 2)."""
        xy = np.asarray(xy, dtype=float)
        sx, sy = self.px_per_unit
        col = self.x0 + (xy[..., 0] - self.xlim[0]) * sx
        row = self.canvas.height - (self.y0 + (xy[..., 1] - self.ylim[0]) * sy)
        return np.stack([col, row], axis=-1)

    def clip(self) -> tuple[int, int, int, int]:
        """The box as pixel bounds (col0, row0, col1, row1), rows from the top."""
        top = self.canvas.height - (self.y0 + self.h)
        return (max(0, int(round(self.x0))), max(0, int(round(top))),
                min(self.canvas.width, int(round(self.x0 + self.w))),
                min(self.canvas.height, int(round(top + self.h))))

    def lines(self, segs: np.ndarray, width_pt, color, *, alpha: float = 1.0, clip: bool = True,
              chain: bool = False) -> None:
        """Round-capped lines (k, 2, 2) in data units, widths [pt] (scalar or (k,)), one batch (see Canvas.lines)."""
        segs = np.asarray(segs, dtype=float)
        if segs.shape[0] == 0:
            return
        self.canvas.lines(self.to_px(segs), width_pt, color, alpha=alpha, clip=self.clip() if clip else None,
                          chain=chain)

    def discs(self, xy: np.ndarray, diameter_pt, color, *, alpha: float = 1.0, clip: bool = True) -> None:
        xy = np.asarray(xy, dtype=float)
        if xy.shape[0] == 0:
            return
        self.canvas.discs(self.to_px(xy), diameter_pt, color, alpha=alpha, clip=self.clip() if clip else None)

    def text(self, x: float, y: float, text: str, **kw) -> None:
        col, row = self.to_px(np.array([x, y]))
        self.canvas.text(float(col), float(row), text, **kw)


class Canvas:
    """A white float RGB picture of ``width_in`` x ``height_in`` inches at ``dpi`` (sizes truncated to whole pixels)."""

    def __init__(self, width_in: float, height_in: float, dpi: float = 100.0, background="#ffffff") -> None:
        self.dpi = float(dpi)
        self.width = int(width_in * dpi + 1e-6)  # whole pixels (a size a rounding error short of one counts it)
        self.height = int(height_in * dpi + 1e-6)
        if self.width < 1 or self.height < 1:
            raise ValueError(f"picture of {self.width} x {self.height} pixels is empty")
        self.width_in = float(width_in)
        self.height_in = float(height_in)
        self.pixels = np.empty((self.height, self.width, 3), dtype=np.float64)
        self.pixels[:] = rgb(background)
        self._cover = np.zeros((self.height, self.width), dtype=np.float64)  # one batch's coverage (kept clear)
        self._texts: list[tuple] = []

    def px(self, pt) -> np.ndarray:
        """Pixels of a length in points."""
        return np.asarray(pt, dtype=float) * self.dpi / 72.0

    def axes(self, box: tuple[float, float, float, float], xlim, ylim, *, equal: bool = False) -> Axes:
        """An :class:`Axes` in ``box`` = (left, bottom, width, height) figure fractions; ``equal``: shrink the
        box about its centre to the data's aspect."""
        x0, y0 = box[0] * self.width_in * self.dpi, box[1] * self.height_in * self.dpi
        w, h = box[2] * self.width_in * self.dpi, box[3] * self.height_in * self.dpi
        xlim = (float(xlim[0]), float(xlim[1]))
        ylim = (float(ylim[0]), float(ylim[1]))
        if equal:
            s = min(w / (xlim[1] - xlim[0]), h / (ylim[1] - ylim[0]))
            nw, nh = s * (xlim[1] - xlim[0]), s * (ylim[1] - ylim[0])
            x0, y0, w, h = x0 + 0.5 * (w - nw), y0 + 0.5 * (h - nh), nw, nh
        return Axes(self, x0, y0, w, h, xlim, ylim)

    def _clip(self, clip) -> tuple[int, int, int, int]:
        return (0, 0, self.width, self.height) if clip is None else clip

    def _batch_box(self, x_lo, x_hi, y_lo, y_hi, clip) -> tuple[int, int, int, int]:
        """The pixel box a batch can touch (its extent, one pixel more), inside ``clip``."""
        c0, r0, c1, r1 = self._clip(clip)
        return (max(c0, int(math.floor(x_lo)) - 1), max(r0, int(math.floor(y_lo)) - 1),
                min(c1, int(math.ceil(x_hi)) + 1), min(r1, int(math.ceil(y_hi)) + 1))

    def _blend(self, color, alpha: float, box) -> None:
        c = rgb(color)
        _blend_cover(self.pixels, self._cover, float(c[0]), float(c[1]), float(c[2]), float(alpha), *box)

    def lines(self, segs_px: np.ndarray, width_pt, color, *, alpha: float = 1.0, clip=None, chain: bool = False) -> None:
        """One batch of round-capped lines (k, 2, 2) in pixels, widths [pt]: their summed coverage (at most 1),
        blended once; ``chain``: the largest coverage instead (consecutive pieces of a path: their overlapping
        caps do not darken the joints)."""
        segs_px = np.asarray(segs_px, dtype=np.float64)
        k = segs_px.shape[0]
        if k == 0:
            return
        half, share = _widths(np.broadcast_to(0.5 * self.px(width_pt), (k,)))
        r = float(half.max())
        box = self._batch_box(segs_px[..., 0].min() - r, segs_px[..., 0].max() + r, segs_px[..., 1].min() - r,
                              segs_px[..., 1].max() + r, clip)
        if box[2] <= box[0] or box[3] <= box[1]:
            return
        _cover_lines(self._cover, np.ascontiguousarray(segs_px[:, 0, 0]), np.ascontiguousarray(segs_px[:, 0, 1]),
                     np.ascontiguousarray(segs_px[:, 1, 0]), np.ascontiguousarray(segs_px[:, 1, 1]),
                     np.ascontiguousarray(half), np.ascontiguousarray(share), not chain, *box)
        self._blend(color, alpha, box)

    def discs(self, centre_px: np.ndarray, diameter_pt, color, *, alpha: float = 1.0, clip=None) -> None:
        """Filled discs (k, 2) in pixels, diameters [pt], each blended with ``alpha`` (overlaps darken)."""
        centre_px = np.asarray(centre_px, dtype=np.float64)
        k = centre_px.shape[0]
        if k == 0:
            return
        half, share = _widths(np.broadcast_to(0.5 * self.px(diameter_pt), (k,)))
        r = float(half.max())
        box = self._batch_box(centre_px[:, 0].min() - r, centre_px[:, 0].max() + r, centre_px[:, 1].min() - r,
                              centre_px[:, 1].max() + r, clip)
        if box[2] <= box[0] or box[3] <= box[1]:
            return
        _cover_discs(self._cover, np.ascontiguousarray(centre_px[:, 0]), np.ascontiguousarray(centre_px[:, 1]),
                     np.ascontiguousarray(half), np.ascontiguousarray(share), float(alpha), *box)
        self._blend(color, 1.0, box)

    def rect(self, col0: float, row0: float, col1: float, row1: float, color) -> None:
        """Fill the pixels whose centres lie in the rectangle (pixels, rows from the top)."""
        c0 = max(0, int(math.ceil(min(col0, col1) - 0.5)))
        c1 = min(self.width, int(math.ceil(max(col0, col1) - 0.5)))
        r0 = max(0, int(math.ceil(min(row0, row1) - 0.5)))
        r1 = min(self.height, int(math.ceil(max(row0, row1) - 0.5)))
        if c1 > c0 and r1 > r0:
            self.pixels[r0:r1, c0:c1] = rgb(color)

    def image(self, col0: int, row0: int, picture: np.ndarray) -> None:
        """Paste an RGB picture (h, w, 3) in [0, 1] with its top-left pixel at (col0, row0), clipped."""
        h, w = picture.shape[:2]
        c0, r0 = max(0, col0), max(0, row0)
        c1, r1 = min(self.width, col0 + w), min(self.height, row0 + h)
        if c1 > c0 and r1 > r0:
            self.pixels[r0:r1, c0:c1] = picture[r0 - row0:r1 - row0, c0 - col0:c1 - col0]

    def text(self, col: float, row: float, text: str, *, size_pt: float = 10.0, color="#000000", ha: str = "left",
             va: str = "baseline") -> None:
        """Text at a pixel, drawn when the picture is saved (on top of everything); ``ha`` left | center | right,
        ``va`` top | center | bottom | baseline (of the last line; lines 1.2 font sizes apart)."""
        if ha not in ("left", "center", "right") or va not in ("top", "center", "bottom", "baseline"):
            raise ValueError(f"bad text alignment ha={ha!r}, va={va!r}")
        self._texts.append((float(col), float(row), str(text), float(size_pt), color, ha, va))

    def text_height(self, size_pt: float) -> float:
        """Height [px] of one line of text (top of "l" to the bottom of "p"), as matplotlib lays it out."""
        _, l_top, _, p_bottom = _font(round(size_pt * self.dpi / 72.0, 2)).getbbox("lp", anchor="ls")
        return float(p_bottom - l_top)

    def to_image(self):
        """The picture as a PIL RGB image, with its text."""
        from PIL import Image, ImageDraw

        data = np.clip(np.rint(self.pixels * 255.0), 0, 255).astype(np.uint8)
        im = Image.fromarray(data, mode="RGB")
        draw = ImageDraw.Draw(im)
        for col, row, text, size_pt, color, ha, va in self._texts:
            font = _font(round(size_pt * self.dpi / 72.0, 2))
            lines = text.split("\n")
            # matplotlib's text box: from the top of "l" to the bottom of "p", lines 1.2 of that apart
            _, l_top, _, p_bottom = font.getbbox("lp", anchor="ls")
            ascent, descent = -l_top, p_bottom
            step = 1.2 * (ascent + descent)
            if va == "top":
                first = row + ascent
            elif va == "bottom":
                first = row - descent - step * (len(lines) - 1)
            elif va == "center":
                first = row + 0.5 * (ascent - descent - step * (len(lines) - 1))
            else:  # baseline of the last line (as matplotlib's multi-line text)
                first = row - step * (len(lines) - 1)
            anchor = {"left": "ls", "center": "ms", "right": "rs"}[ha]
            fill = tuple(int(round(255 * v)) for v in rgb(color))
            for i, line in enumerate(lines):
                draw.text((col, first + i * step), line, font=font, fill=fill, anchor=anchor)
        return im

    def save_png(self, path: str | os.PathLike) -> None:
        """Write the picture as a PNG (with its resolution) to ``path`` (an open staging name: the caller
        makes it atomic)."""
        self.to_image().save(path, format="PNG", dpi=(self.dpi, self.dpi))
