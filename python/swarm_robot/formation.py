"""The paper's identity-less formation law (Sun, Xu, Liu and Lü) as a
Python robot: a numpy port of `agent/formation/src` (`negotiation.rs`,
`forces.rs`, `brain.rs`; the gray shapes in `shape.py`).

Run by `swarm run CONFIG --agent "python3 -m swarm_robot.formation"`. The
robot reads the shapes and gains from the spec the supervisor writes for
every robot (`spec.rs`' `RobotSpec`), and broadcasts its interpretation in
the layout every brain uses (`brain::encode`) under its kind (`KIND`, the
Rust `interpretation::KIND`), so the observer's metrics read it like a Rust
robot's, and it negotiates only with payloads of that kind. Bits differ
from `swarm-agent` (numpy sums in another order); behaviour does not.
"""

import math
import os
import sys

import numpy as np

from .messages import kind
from .shape import GrayShape, Placement, parse_rows, span

PI = math.pi

#: The interpretation's kind: `swarm_shape::interpretation::KIND`.
KIND = kind("swarm/interpretation")


def psi(z):
    """(1 + cos(pi z)) / 2 on [0, 1], 0 beyond (arrays too)."""
    z = np.asarray(z, dtype=np.float64)
    return np.where(z >= 1.0, 0.0, (1.0 + np.cos(PI * np.maximum(z, 0.0))) / 2.0)


def unit(d):
    n = math.hypot(d[0], d[1])
    return (d[0] / n, d[1] / n) if n > 0.0 else (0.0, 0.0)


class Gains:
    def __init__(self, spec):
        self.c1, self.mu1, self.c3, self.mu2 = spec["c1"], spec["mu1"], spec["c3"], spec["mu2"]


def negotiate(me, nb, reference, time_varying, g, dt):
    """One negotiation step (eqs. 2-5) of `me` (9 words: p, v, dv, phi, w,
    dw) given the neighbours' broadcasts `nb` (k x 9): the decisions of
    `negotiation::step` (eq. 3 with `- sum`, the reference as one more
    neighbour, angles not wrapped)."""
    if reference is not None:
        nb = np.vstack([nb, reference[None, :]])
    gamma = float(len(nb))
    p, v, phi, w = me[0:2], me[2:4], me[6], me[7]
    dv, dw = np.zeros(2), 0.0
    if gamma > 0.0:
        sp = (p - nb[:, 0:2]).sum(axis=0)
        sv = (v - nb[:, 2:4]).sum(axis=0)
        sphi = float((phi - nb[:, 6]).sum())
        sw = float((w - nb[:, 7]).sum())
        c2 = g.mu1 + g.c1 / (g.mu1 * gamma)
        c4 = g.mu2 + g.c3 / (g.mu2 * gamma)
        dv = -(g.c1 * sp + c2 * sv)
        dw = -(g.c3 * sphi + c4 * sw)
    if not time_varying:
        dv = dv - v
        dw -= w
    elif gamma > 0.0:
        dv = dv + nb[:, 4:6].sum(axis=0) / gamma
        dw += float(nb[:, 8].sum()) / gamma
    out = me.copy()
    out[4:6], out[8] = dv, dw
    out[2:4] = v + dv * dt
    out[0:2] = p + out[2:4] * dt
    out[7] = w + dw * dt
    out[6] = phi + out[7] * dt
    return out


def darkest_cell(shape, pl, p, xi_i, r_sense):
    """rho_k: inside the gray shape the darkest cell within r_sense strictly
    darker than the robot's, ties to the nearer (then scan order); outside,
    the nearest gray cell. None if no cell qualifies."""
    if xi_i < 1.0:
        w = Disc(shape, pl, p, r_sense)
        if w.empty:
            return None
        xi = w.window(shape.xi)
        ok = w.inside & (xi < xi_i)
        if not ok.any():
            return None
        # The darkest, then the nearest, then the first in scan order (y, x).
        xi_ok = np.where(ok, xi, np.inf)
        d2 = np.where(xi_ok == xi_ok.min(), w.d2, np.inf)
        y, x = np.unravel_index(int(np.argmin(d2)), d2.shape)
        return w.x0 + int(x), w.y0 + int(y)
    q = pl.to_cells(p)
    if len(shape.gray_x) == 0:
        return None
    d2 = (shape.gray_x - q[0]) ** 2 + (shape.gray_y - q[1]) ** 2
    k = int(np.argmin(d2))
    return int(shape.gray_cells[k, 0]), int(shape.gray_cells[k, 1])


def forming(shape, pl, p, r_sense, kappa1):
    """f_form = kappa1 (1 - cos(pi xi_i)) g_ik."""
    c = pl.cell_of(p)
    xi_i = shape.xi_at(c[0], c[1])
    if xi_i == 0.0:
        return (0.0, 0.0)
    k = darkest_cell(shape, pl, p, xi_i, r_sense)
    if k is None:
        return (0.0, 0.0)
    pk = pl.to_world(k)
    g = unit((pk[0] - p[0], pk[1] - p[1]))
    s = kappa1 * (1.0 - math.cos(PI * xi_i))
    return (s * g[0], s * g[1])


class Disc:
    """The window of cells covering a disc of `radius` (m) around `p`: cell
    coordinates `xs`, `ys`, squared distances `d2` (cells) and the cells
    inside; `black` is the window of the shape's black cells."""

    def __init__(self, shape, pl, p, radius):
        q = pl.to_cells(p)
        self.r = radius / pl.cell
        (x0, x1), (y0, y1) = span(q[0], self.r, shape.width), span(q[1], self.r, shape.height)
        self.empty = x0 > x1 or y0 > y1
        if self.empty:
            return
        self.x0, self.x1, self.y0, self.y1 = x0, x1, y0, y1
        # Broadcast: xs is a row (1, w), ys a column (h, 1).
        self.ys, self.xs = np.ogrid[y0 : y1 + 1, x0 : x1 + 1]
        self.d2 = (self.xs - q[0]) ** 2 + (self.ys - q[1]) ** 2
        self.inside = self.d2 <= self.r * self.r
        self.black = self.window(shape.black)

    def window(self, cells):
        return cells[self.y0 : self.y1 + 1, self.x0 : self.x1 + 1]


def stabilizing(shape, pl, p, r_avoid, kappa2):
    """f_stab = kappa2 (centroid of the black cells within r_avoid - p)."""
    w = Disc(shape, pl, p, r_avoid)
    if w.empty:
        return (0.0, 0.0)
    sel = w.inside & w.black
    m = int(sel.sum())
    if m == 0:
        return (0.0, 0.0)
    c = pl.to_world((float((sel * w.xs).sum()) / m, float((sel * w.ys).sum()) / m))
    return (kappa2 * (c[0] - p[0]), kappa2 * (c[1] - p[1]))


def avoiding(p, others, r_avoid, kappa3):
    """f_avoid = -kappa3 sum psi(|p_j - p_i| / r_avoid) g_ij."""
    if len(others) == 0:
        return np.zeros(2)
    d = others - p
    d2 = (d * d).sum(axis=1)
    near = (d2 < r_avoid * r_avoid) & (d2 != 0.0)
    if not near.any():
        return np.zeros(2)
    d, dist = d[near], np.sqrt(d2[near])
    s = kappa3 * psi(dist / r_avoid) / dist
    return -(s[:, None] * d).sum(axis=0)


def exploring(shape, pl, p, others, r_sense, occupy, gain):
    """The mean-shift exploration term (`[formation] explore`): gain (m - p),
    m the psi-weighted mean of the unoccupied black cells within r_sense."""
    w = Disc(shape, pl, p, r_sense)
    if w.empty:
        return (0.0, 0.0)
    free = w.black.copy()
    for o in others:
        cx, cy = pl.cell_of(o)
        lx, hx = max(cx - occupy, w.x0), min(cx + occupy, w.x1)
        ly, hy = max(cy - occupy, w.y0), min(cy + occupy, w.y1)
        if lx <= hx and ly <= hy:
            free[ly - w.y0 : hy - w.y0 + 1, lx - w.x0 : hx - w.x0 + 1] = False
    k = np.where(free, psi(np.sqrt(w.d2) / w.r), 0.0)
    sw = float(k.sum())
    if sw == 0.0:
        return (0.0, 0.0)
    m = pl.to_world((float((k * w.xs).sum()) / sw, float((k * w.ys).sum()) / sw))
    return (gain * (m[0] - p[0]), gain * (m[1] - p[1]))


class FormationBrain:
    """One robot: its interpretation of the shape's pose, and the control law
    u = f_form + f_stab + f_avoid + f_align (+ f_explore)."""

    def __init__(self, spec, heading):
        law = spec.get("law", "IdentityLess")
        if law != "IdentityLess":
            raise ValueError(f"swarm_robot.formation runs the identity-less law only; the config asks for {law!r}")
        self.spec = spec
        self.gains = Gains(spec)
        self.time_varying = bool(spec["time_varying"])
        self.shapes = [GrayShape(parse_rows(rows), spec["gray_levels"]) for rows in spec["shapes"]]
        self.heading = heading
        self.state = None
        self.unreadable = None

    def learn(self, target):
        """Reads the shapes drawn during the run up to `target` (see
        `agent.read_spec`); if one cannot be read, the robot goes on with the
        last shape it knows and tries again when the target changes."""
        d = self.spec.get("spec_dir")
        while d and len(self.shapes) <= target:
            path = os.path.join(d, f"shape-{len(self.shapes)}.txt")
            try:
                with open(path, "rb") as f:
                    rows = f.read(4 << 20).decode("utf-8").splitlines()
                self.shapes.append(GrayShape(parse_rows(rows), self.spec["gray_levels"]))
            except (OSError, ValueError) as e:
                print(f"swarm_robot.formation: target {target}: {path}: {e}", file=sys.stderr)
                self.unreadable = target
                break

    def act(self, s):
        sp = self.spec
        if s.target >= len(self.shapes) and self.unreadable != s.target:
            self.learn(s.target)
        if self.state is None:
            p0 = sp["shape_at"] if sp.get("shape_at") is not None else s.position
            self.state = np.array([p0[0], p0[1], 0, 0, 0, 0, self.heading, 0, 0], dtype=np.float64)
        nbs = s.neighbours
        told = s.told(KIND)[:, :9]
        reference = None
        if self.time_varying and s.reference is not None:
            r = s.reference
            reference = np.array([*r.position, *r.velocity, *r.accel, r.heading, r.turn_rate, r.turn_accel])
        me = negotiate(self.state, told, reference, self.time_varying, self.gains, s.dt)
        self.state = me

        shape = self.shapes[min(s.target, len(self.shapes) - 1)]
        cell = shape.cell_size(max(s.robots, 1), sp["r_avoid"])
        pl = Placement(shape, me[0:2], me[6], cell)
        p, v = (float(s.position[0]), float(s.position[1])), s.velocity
        others = nbs["position"]
        f_form = forming(shape, pl, p, sp["r_sense"], sp["kappa1"])
        f_stab = stabilizing(shape, pl, p, sp["r_avoid"], sp["kappa2"])
        f_avoid = avoiding(s.position, others, sp["r_avoid"], sp["kappa3"])
        # The formation's velocity field at the robot and its rigid-body derivative.
        r = s.position - me[0:2]
        jr = np.array([-r[1], r[0]])
        w = me[7]
        v_hat = me[2:4] + w * jr
        dv_hat = me[4:6] + me[8] * jr - w * w * r
        f_align = -(v - nbs["velocity"]).sum(axis=0) + sp["kappa4"] * (v_hat - v) + dv_hat
        accel = np.array(f_form) + np.array(f_stab) + f_avoid + f_align
        if sp.get("explore"):
            occupy = max(int(math.floor(sp["r_avoid"] / 2.0 / cell)), 1)
            accel = accel + np.array(exploring(shape, pl, p, others, sp["r_sense"], occupy, sp["explore_gain"]))
        return accel, me


def make(spec, heading):
    """A fresh formation robot with its initial heading interpretation."""
    return FormationBrain(spec, heading).act


def main():
    from .agent import main_with

    main_with(make=make, kind=KIND)


if __name__ == "__main__":
    main()
