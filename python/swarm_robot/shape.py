"""Gray shapes and their placement in the world, in numpy: a port of
`agent/formation/src/gray.rs` (and the ASCII reader of `shape.rs`).

Cells are indexed `[y, x]`, y up (row 0 is the bottom row, as in Rust).
"""

import math

import numpy as np


def parse_rows(rows):
    """A binary grid from rows top to bottom (`#` black, `.` white), as the
    robot spec carries them: `black[y, x]`, y up."""
    rows = [r.rstrip("\r") for r in rows if r.strip() and not r.startswith(";")]
    if not rows:
        raise ValueError("a shape has no rows")
    width = len(rows[0])
    if any(len(r) != width for r in rows) or any(c not in "#." for r in rows for c in r):
        raise ValueError("a shape's rows must be equally wide, of '#' and '.'")
    black = np.array([[c == "#" for c in r] for r in reversed(rows)], dtype=bool)
    return black


class GrayShape:
    """The binary grid padded by `levels` cells on every side, each cell
    holding xi = min(1, D8 / h), D8 the chessboard distance to the nearest
    black cell (eq. 6; black stays 0)."""

    def __init__(self, black, levels):
        levels = max(1, int(levels))
        pad = levels
        h, w = black.shape[0] + 2 * pad, black.shape[1] + 2 * pad
        grid = np.zeros((h, w), dtype=bool)
        grid[pad : pad + black.shape[0], pad : pad + black.shape[1]] = black
        d = np.where(grid, 0, levels).astype(np.int64)
        big = levels + 1
        while True:
            p = np.pad(d, 1, constant_values=big)
            m = d.copy()
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    if dy or dx:
                        m = np.minimum(m, p[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] + 1)
            m = np.where(grid, 0, m)
            if np.array_equal(m, d):
                break
            d = m
        self.levels = levels
        self.width, self.height = w, h
        self.xi = np.minimum(d / float(levels), 1.0)
        ys, xs = np.nonzero(self.xi == 0.0)  # scan order: y, then x
        self.n_cell = len(xs)
        n = max(self.n_cell, 1)
        c = (xs.sum() / n, ys.sum() / n)
        dist = (xs - c[0]) ** 2 + (ys - c[1]) ** 2
        k = int(np.argmin(dist)) if self.n_cell else 0
        self.centre = (int(xs[k]), int(ys[k])) if self.n_cell else (0, 0)
        gy, gx = np.nonzero(self.xi < 1.0)
        self.gray_x, self.gray_y = gx.astype(np.float64), gy.astype(np.float64)
        self.gray_cells = np.stack([gx, gy], axis=1)
        self.black = self.xi == 0.0

    def xi_at(self, x, y):
        """xi of a cell, 1 outside the padded grid."""
        if x < 0 or y < 0 or x >= self.width or y >= self.height:
            return 1.0
        return float(self.xi[y, x])

    def cell_size(self, n_robot, r_avoid):
        """l_cell of eq. (1)."""
        return math.sqrt(math.sqrt(3.0) / 2.0 * max(n_robot, 1) / max(self.n_cell, 1)) * r_avoid


def round_half_away(x):
    """Nearest integer, halves away from zero (Rust's `f64::round`)."""
    f = math.floor(x)
    d = x - f
    return f + 1 if d > 0.5 or (d == 0.5 and x > 0.0) else f


def span(q, radius, length):
    """Cells covering a disc of `radius` cells around `q`, clipped: (lo, hi) inclusive."""
    return max(math.ceil(q - radius), 0), min(math.floor(q + radius), length - 1)


class Placement:
    """A shape's pose: where rho_cen is, its heading and its cell size."""

    def __init__(self, shape, centre, heading, cell):
        self.centre = (float(centre[0]), float(centre[1]))
        self.cell = cell
        self.sin, self.cos = math.sin(heading), math.cos(heading)
        self.rho = (float(shape.centre[0]), float(shape.centre[1]))

    def to_cells(self, p):
        dx, dy = p[0] - self.centre[0], p[1] - self.centre[1]
        return (
            (self.cos * dx + self.sin * dy) / self.cell + self.rho[0],
            (-self.sin * dx + self.cos * dy) / self.cell + self.rho[1],
        )

    def to_world(self, q):
        x, y = (q[0] - self.rho[0]) * self.cell, (q[1] - self.rho[1]) * self.cell
        return (self.cos * x - self.sin * y + self.centre[0], self.sin * x + self.cos * y + self.centre[1])

    def cell_of(self, p):
        q = self.to_cells(p)
        return round_half_away(q[0]), round_half_away(q[1])
