"""``ibec3 pattern``: a self-contained page that flashes a checkerboard full screen, or
a ChArUco board or an AprilGrid to print (:func:`charuco_svg`, :func:`aprilgrid_svg`) or
to flash.

For calibrating with a still camera in front of a screen (``target_motion: flashing``).
The page draws ``(cols + 1) x (rows + 1)`` squares as large as the window allows, with a
black margin. Only the white squares toggle (white, black, white, ...); the black squares
and the margin never change, so the event counts over whole periods show a filled
board with a still margin around it, as a printed board has. Toggles happen on display
refreshes (``requestAnimationFrame``), the nearest whole number of frames to the asked
rate; the rate actually shown is printed on the page. A marker board's page shows the
board as printed (its SVG) and toggles all of its white, page margin included, between
white and black (the still black around it shows where the page ends).

Keys: space holds the board on (to measure a square), f full screen, h hides the text,
+ and - change the rate. URL parameters ``cols``, ``rows``, ``rate`` override the
values the page was written with; ``hold=1`` starts held. The page writes its state
into ``<body data-...>`` attributes (toggles, square size in CSS and device pixels), for
tests and for anyone who wants to check it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .core.camera_info import atomic_write_bytes
from .core.markers import AprilGridSpec, CharucoSpec, black_squares, marker_cells, tag_images
from .errors import ArgumentError

__all__ = ['pattern_html', 'write_pattern', 'charuco_svg', 'aprilgrid_svg', 'board_svg',
           'write_board_svg']

_PAGE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>ibec3 flashing checkerboard</title>
<style>
  html, body { margin: 0; height: 100%; background: #000; overflow: hidden; }
  canvas { display: block; width: 100vw; height: 100vh; }
  #info { position: fixed; left: 8px; top: 6px; color: #888; font: 13px/1.4 sans-serif;
          white-space: pre; pointer-events: none; }
</style>
</head>
<body>
<canvas id="board"></canvas>
<div id="info"></div>
<script>
"use strict";
const written = __SETTINGS__;
const query = new URLSearchParams(location.search);
const cols = parseInt(query.get("cols") || written.cols, 10);
const rows = parseInt(query.get("rows") || written.rows, 10);
let rateHz = parseFloat(query.get("rate") || written.rate_hz);
let hold = query.get("hold") === "1";
const canvas = document.getElementById("board");
const info = document.getElementById("info");
const ctx = canvas.getContext("2d");
let squareCss = 0, lit = true, toggles = 0, frames = 0, frameMs = 1000 / 60;
let lastStamp = null, sinceToggle = 0;
// A marker board: its SVG, drawn whole as large as fits (a twentieth of the window free).
let boardImage = null, boardDev = [0, 0];
if (written.board_svg) {
  boardImage = new Image();
  boardImage.onload = layout;
  boardImage.src = "data:image/svg+xml;base64," + btoa(written.board_svg);
}

function layout() {
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.round(innerWidth * dpr);
  canvas.height = Math.round(innerHeight * dpr);
  // Whole device pixels per square, a margin of at least one square all round.
  const squareDev = Math.max(1, Math.floor(Math.min(canvas.width / (cols + 3),
                                                    canvas.height / (rows + 3))));
  squareCss = squareDev / dpr;
  if (boardImage) {
    const [wM, hM] = written.board_m;
    const devPerM = 0.95 * Math.min(canvas.width / wM, canvas.height / hM);
    boardDev = [Math.round(wM * devPerM), Math.round(hM * devPerM)];
    squareCss = written.unit_m * devPerM / dpr;
  }
  document.body.dataset.squareCssPx = squareCss.toFixed(2);
  document.body.dataset.squareDevicePx = (squareCss * dpr).toFixed(1);
  draw(squareDev);
}

function draw(squareDev) {
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (!lit) return;
  if (boardImage) {
    if (boardImage.complete && boardImage.naturalWidth)
      ctx.drawImage(boardImage, Math.floor((canvas.width - boardDev[0]) / 2),
                    Math.floor((canvas.height - boardDev[1]) / 2), boardDev[0], boardDev[1]);
    return;
  }
  const x0 = Math.floor((canvas.width - (cols + 1) * squareDev) / 2);
  const y0 = Math.floor((canvas.height - (rows + 1) * squareDev) / 2);
  ctx.fillStyle = "#fff";
  for (let r = 0; r <= rows; r++)
    for (let c = 0; c <= cols; c++)
      if ((r + c) % 2 === 0) ctx.fillRect(x0 + c * squareDev, y0 + r * squareDev,
                                          squareDev, squareDev);
}

function framesPerHalfCycle() {
  return Math.max(1, Math.round(1000 / (2 * rateHz) / frameMs));
}

function describe() {
  const n = framesPerHalfCycle();
  const shownHz = 1000 / (2 * n * frameMs);
  document.body.dataset.toggles = String(toggles);
  document.body.dataset.rateHz = shownHz.toFixed(2);
  const unit = written.unit || "square";
  info.textContent =
    (written.title || `${cols}x${rows} inner corners (${cols + 1}x${rows + 1} squares)`) + ", " +
    `${hold ? "held on" : "flashing at " + shownHz.toFixed(1) + " Hz"} ` +
    `(${n} frame${n > 1 ? "s" : ""} on, ${n} off at ${(1000 / frameMs).toFixed(0)} Hz)\n` +
    `${unit}: ${squareCss.toFixed(1)} CSS px = ${document.body.dataset.squareDevicePx} ` +
    `screen px. Its size in metres is --square: measure one ${unit} with a ruler ` +
    `(space holds the board),\nor take screen width in mm / screen width in px x ` +
    `${document.body.dataset.squareDevicePx} px / 1000.\n` +
    `keys: space hold, f full screen, h hide this text, + / - rate. ` +
    `Keep the camera still while the board flashes; move it, hold it again.`;
}

function tick(stamp) {
  if (lastStamp !== null) {
    // A running estimate of the display's frame time (robust to a dropped frame).
    const dt = stamp - lastStamp;
    if (dt > 2 && dt < 100) frameMs = 0.95 * frameMs + 0.05 * dt;
  }
  lastStamp = stamp;
  frames++;
  if (hold) {
    if (!lit) { lit = true; draw(Math.round(squareCss * (devicePixelRatio || 1))); }
  } else if (++sinceToggle >= framesPerHalfCycle()) {
    sinceToggle = 0;
    lit = !lit;
    toggles++;
    draw(Math.round(squareCss * (devicePixelRatio || 1)));
  }
  if (frames % 30 === 0 || frames < 3) describe();
  requestAnimationFrame(tick);
}

addEventListener("resize", layout);
addEventListener("keydown", (e) => {
  if (e.key === " ") hold = !hold;
  else if (e.key === "f") (document.fullscreenElement ? document.exitFullscreen()
                            : document.documentElement.requestFullscreen());
  else if (e.key === "h") info.style.display = info.style.display === "none" ? "" : "none";
  else if (e.key === "+") rateHz = Math.min(60, rateHz * 1.25);
  else if (e.key === "-") rateHz = Math.max(0.5, rateHz / 1.25);
  describe();
});
layout();
describe();
requestAnimationFrame(tick);
</script>
</body>
</html>
"""


def pattern_html(*, cols: int, rows: int, rate_hz: float,
                 markers: CharucoSpec | AprilGridSpec | None = None) -> str:
    """The page's text: a ``cols`` x ``rows`` inner-corner board flashing at ``rate_hz``
    full on/off cycles per second, or the marker board ``markers`` (its SVG, whose white
    flashes)."""
    if cols < 2 or rows < 2:
        raise ArgumentError(f'a board needs at least 2x2 inner corners, got {cols}x{rows}')
    if not 0 < rate_hz <= 60:
        raise ArgumentError(f'rate must be in (0, 60] Hz, got {rate_hz}')
    settings = {'cols': int(cols), 'rows': int(rows), 'rate_hz': float(rate_hz)}
    if markers is not None:
        svg = board_svg(markers)
        width_mm, height_mm = (float(v) for v in re.search(
            r'viewBox="0 0 ([\d.]+) ([\d.]+)"', svg).groups())
        title = re.search('<title>(.*)</title>', svg).group(1)
        april = isinstance(markers, AprilGridSpec)
        settings.update(board_svg=svg, board_m=[width_mm * 1e-3, height_mm * 1e-3],
                        unit='tag' if april else 'square',
                        unit_m=markers.tag_size_m if april else markers.square_size_m,
                        title=title)
    return _PAGE.replace('__SETTINGS__', json.dumps(settings))


def write_pattern(path: str | Path, *, cols: int, rows: int, rate_hz: float,
                  markers: CharucoSpec | AprilGridSpec | None = None) -> Path:
    """Write the page (atomically); return its path."""
    return atomic_write_bytes(Path(path), pattern_html(cols=cols, rows=rows, rate_hz=rate_hz,
                                                       markers=markers).encode('utf-8'),
                              keep_backup=False)


def charuco_svg(spec: CharucoSpec, *, margin_m: float | None = None) -> str:
    """An SVG of a ChArUco board at true size (millimetres): its squares, markers (each
    cell a rectangle) and a white margin (default: one square), in OpenCV's layout."""
    s = spec.square_size_m
    margin = s if margin_m is None else margin_m
    cells = marker_cells(spec)
    black = black_squares(spec)
    n = cells.shape[2]
    cell = spec.marker_size_m / n
    offset = 0.5 * (s - spec.marker_size_m)
    squares_x, squares_y = spec.cols + 1, spec.rows + 1
    width, height = squares_x * s + 2 * margin, squares_y * s + 2 * margin
    rects = []
    for row in range(squares_y):
        for col in range(squares_x):
            x, y = margin + col * s, margin + row * s
            if black[row, col]:
                rects.append((x, y, s, s))
                continue
            for j, i in zip(*np.nonzero(cells[row, col])):
                rects.append((x + offset + i * cell, y + offset + j * cell, cell, cell))
    return _svg(width, height, f'ChArUco {squares_x}x{squares_y} squares of {_mm(s)} mm, '
                f'markers {_mm(spec.marker_size_m)} mm, {spec.dictionary}'
                + (', legacy layout' if spec.legacy else ''), rects)


def _mm(v: float) -> str:
    """Metres as millimetres, to 0.1 um, without trailing zeros."""
    return f'{1e3 * v:.4f}'.rstrip('0').rstrip('.')


def _svg(width_m: float, height_m: float, title: str,
         rects: list[tuple[float, float, float, float]]) -> str:
    """A page of black rectangles (x, y, width, height, metres, y down) on white, at true
    size."""
    body = '\n'.join(f'<rect x="{_mm(x)}" y="{_mm(y)}" width="{_mm(w)}" height="{_mm(h)}"/>'
                     for x, y, w, h in rects)
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{_mm(width_m)}mm" '
            f'height="{_mm(height_m)}mm" viewBox="0 0 {_mm(width_m)} {_mm(height_m)}" '
            f'shape-rendering="crispEdges">\n<title>{title}</title>\n'
            f'<rect width="100%" height="100%" fill="#fff"/>\n<g fill="#000">\n{body}\n</g>\n'
            f'</svg>\n')


def aprilgrid_svg(spec: AprilGridSpec, *, margin_m: float | None = None) -> str:
    """An SVG of an AprilGrid at true size (millimetres) as Kalibr prints it: tag 0 at
    the bottom left, each tag's bits and the corner squares as rectangles, and a white
    margin (default: one tag spacing beyond the corner squares)."""
    s = spec.tag_size_m
    gap = s * spec.tag_spacing
    margin = gap if margin_m is None else margin_m
    tags = tag_images(spec)
    bit = s / spec.bits
    pitch = s + gap
    width = spec.cols * pitch + gap + 2 * margin
    height = spec.rows * pitch + gap + 2 * margin
    rects = []
    for row in range(spec.rows):
        # The page's y runs down; tag row 0 is the bottom one.
        y = margin + gap + (spec.rows - 1 - row) * pitch
        for col in range(spec.cols):
            x = margin + gap + col * pitch
            rects.extend((x + i * bit, y + j * bit, bit, bit)
                         for j, i in zip(*np.nonzero(tags[row, col])))
            rects.extend((cx, cy, gap, gap) for cx in (x - gap, x + s) for cy in (y - gap, y + s))
    # Corner squares are shared by neighbouring tags: each drawn once.
    rects = list(dict.fromkeys(rects))
    return _svg(width, height, f'AprilGrid {spec.cols}x{spec.rows} tags of {_mm(s)} mm, spacing '
                f'{spec.tag_spacing:g} (Kalibr: tagSize {s:g}, tagSpacing {spec.tag_spacing:g}), '
                't36h11', rects)


def board_svg(spec: CharucoSpec | AprilGridSpec) -> str:
    """The SVG of a marker board: :func:`charuco_svg` or :func:`aprilgrid_svg`."""
    return aprilgrid_svg(spec) if isinstance(spec, AprilGridSpec) else charuco_svg(spec)


def write_board_svg(path: str | Path, spec: CharucoSpec | AprilGridSpec) -> Path:
    """Write :func:`board_svg` (atomically); return its path."""
    return atomic_write_bytes(Path(path), board_svg(spec).encode('utf-8'), keep_backup=False)
