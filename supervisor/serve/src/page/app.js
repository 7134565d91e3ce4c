// The live view: frames over a WebSocket, actions as scenario events in JSON.
// Plain canvas, no framework, nothing fetched but this server's own API.
"use strict";
const token = new URLSearchParams(location.hash.slice(1)).get("token") || "";
const $ = (id) => document.getElementById(id);
const view = $("view"), vctx = view.getContext("2d");
const chart = $("chart"), cctx = chart.getContext("2d");
const grid = $("grid"), gctx = grid.getContext("2d");

let run = null;          // /api/state's run
let frame = null;        // the newest frame
const trails = new Map(); // slot -> [[x, y], ...]
const TRAIL = 90;
const history = [];      // [time, entering, coverage]
let box = null;          // the world rectangle the view shows
let drag = null;         // {from, to} in world coordinates while dragging

async function api(path, body) {
  const opts = { headers: { Authorization: "Bearer " + token } };
  if (body !== undefined) {
    opts.method = "POST";
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  const data = await r.json().catch(() => ({ error: r.statusText }));
  return { ok: r.ok, status: r.status, data };
}

function say(text, bad) {
  const m = $("message");
  m.textContent = text;
  m.className = bad ? "bad" : "quiet";
}

async function act(body) {
  const r = await api("/api/action", body);
  if (r.ok) say("sent " + body.action + " (#" + r.data.id + "): it takes effect at the next tick");
  else say(r.status + ": " + r.data.error, true);
  return r;
}

async function refresh() {
  const r = await api("/api/state");
  if (!r.ok) { say(r.status + ": " + r.data.error, true); return; }
  run = r.data.run;
  $("config").textContent = run.config.split("/").pop();
  $("config").title = run.config;
  const log = $("log");
  log.innerHTML = "";
  for (const a of run.applied) {
    const li = document.createElement("li");
    li.textContent = a.action + " at tick " + a.tick + " (" + a.time.toFixed(2) + " s)";
    log.appendChild(li);
  }
  log.scrollTop = log.scrollHeight;
}

function connect() {
  const ws = new WebSocket("ws://" + location.host + "/api/frames?token=" + encodeURIComponent(token));
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "ok"; };
  ws.onclose = () => {
    $("conn").textContent = run && run.ended ? "run ended" : "disconnected";
    $("conn").className = "bad";
    refresh();
  };
  ws.onmessage = (m) => {
    const f = JSON.parse(m.data);
    const shapesChanged = !frame || f.shapes !== frame.shapes;
    const applied = run ? run.applied.length : 0;
    frame = f;
    for (const [x, y, , slot] of f.robots) {
      let t = trails.get(slot);
      if (!t) { t = []; trails.set(slot, t); }
      t.push([x, y]);
      if (t.length > TRAIL) t.shift();
    }
    const alive = new Set(f.robots.map((r) => r[3]));
    for (const slot of trails.keys()) if (!alive.has(slot)) trails.delete(slot);
    if (f.entering !== null) history.push([f.time, f.entering, f.coverage]);
    while (history.length && history[0][0] < f.time - 60) history.shift();
    $("time").textContent = f.time.toFixed(2);
    $("robots").textContent = f.robots.filter((r) => !r[2]).length;
    $("entering").textContent = f.entering === null ? "–" : (100 * f.entering).toFixed(1) + " %";
    $("coverage").textContent = f.coverage === null ? "–" : (100 * f.coverage).toFixed(1) + " %";
    $("frozen").textContent = f.robots.filter((r) => r[4] && !r[2]).length;
    if (f.loop_us) {
      $("loop-box").style.visibility = "visible";
      $("loop").textContent = fmtUs(f.loop_us[0]) + " / " + fmtUs(f.loop_us[1]);
    }
    $("lost").textContent = f.frames_lost;
    $("rejected").textContent = f.rejected;
    if (shapesChanged || f.tick % 30 === 0 || applied === 0) refresh();
  };
}

// Microseconds for a person: µs below 10 ms, ms above.
function fmtUs(us) {
  return us < 10000 ? us.toFixed(0) + " µs" : (us / 1000).toFixed(1) + " ms";
}

// ---- the view ------------------------------------------------------------

function shapeCorners(p) {
  // Placement::to_world on each black cell's corners.
  const s = run && run.shapes[p.index];
  if (!s) return [];
  const c = Math.cos(p.heading), n = Math.sin(p.heading), h = 0.5;
  const w = (qx, qy) => {
    const dx = (qx - s.centre[0]) * p.cell, dy = (qy - s.centre[1]) * p.cell;
    return [c * dx - n * dy + p.centre[0], n * dx + c * dy + p.centre[1]];
  };
  return s.black.map(([x, y]) => [w(x - h, y - h), w(x + h, y - h), w(x + h, y + h), w(x - h, y + h)]);
}

function fit(cells) {
  let [x0, y0, x1, y1] = [Infinity, Infinity, -Infinity, -Infinity];
  const take = (x, y) => { x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y); };
  for (const r of frame.robots) take(r[0], r[1]);
  for (const q of cells) for (const [x, y] of q) take(x, y);
  if (frame.reference) take(frame.reference[0], frame.reference[1]);
  if (!isFinite(x0)) return;
  const m = 0.12 * Math.max(x1 - x0, y1 - y0, 2);
  const want = [x0 - m, y0 - m, x1 + m, y1 + m];
  if (!box) box = want;
  else if (!drag) box = box.map((v, i) => v + 0.08 * (want[i] - v));
}

function scale() {
  const s = Math.min(view.width / (box[2] - box[0]), view.height / (box[3] - box[1]));
  const ox = (view.width - s * (box[2] - box[0])) / 2, oy = (view.height - s * (box[3] - box[1])) / 2;
  return { s, ox, oy };
}
function toScreen([x, y]) {
  const { s, ox, oy } = scale();
  return [ox + s * (x - box[0]), view.height - oy - s * (y - box[1])];
}
function toWorld(px, py) {
  const { s, ox, oy } = scale();
  return [(px - ox) / s + box[0], (view.height - oy - py) / s + box[1]];
}

function drawView() {
  vctx.clearRect(0, 0, view.width, view.height);
  if (!frame) return;
  const cells = frame.shape ? shapeCorners(frame.shape) : [];
  fit(cells);
  if (!box) return;
  vctx.fillStyle = "rgba(37, 99, 235, 0.13)";
  vctx.strokeStyle = "rgba(37, 99, 235, 0.25)";
  for (const q of cells) {
    vctx.beginPath();
    q.forEach((p, i) => { const [x, y] = toScreen(p); i ? vctx.lineTo(x, y) : vctx.moveTo(x, y); });
    vctx.closePath();
    vctx.fill();
  }
  for (const t of trails.values()) {
    for (let i = 1; i < t.length; i++) {
      vctx.strokeStyle = "rgba(100, 116, 139, " + (0.5 * i / t.length).toFixed(3) + ")";
      vctx.beginPath();
      vctx.moveTo(...toScreen(t[i - 1]));
      vctx.lineTo(...toScreen(t[i]));
      vctx.stroke();
    }
  }
  const r = Math.max(2.5, scale().s * 0.05);
  for (const [x, y, inert, , frozen, lx, ly] of frame.robots) {
    const [sx, sy] = toScreen([x, y]);
    vctx.fillStyle = inert ? "#9ca3af" : frozen ? "#0ea5e9" : "#1d2330";
    vctx.beginPath();
    vctx.arc(sx, sy, r, 0, 2 * Math.PI);
    vctx.fill();
    // A quadrotor's lean: its thrust axis seen from above, 20 degrees about 3 radii.
    if (lx || ly) {
      vctx.strokeStyle = "#c2410c";
      vctx.beginPath();
      vctx.moveTo(sx, sy);
      vctx.lineTo(sx + 9 * r * lx, sy - 9 * r * ly);
      vctx.stroke();
    }
  }
  if (frame.reference) arrow(frame.reference, "#c2410c");
  if (drag) drawDrag();
}

function arrow([x, y, h], colour) {
  const [sx, sy] = toScreen([x, y]);
  vctx.strokeStyle = vctx.fillStyle = colour;
  vctx.lineWidth = 2;
  vctx.beginPath();
  vctx.arc(sx, sy, 5, 0, 2 * Math.PI);
  vctx.moveTo(sx, sy);
  vctx.lineTo(sx + 28 * Math.cos(h), sy - 28 * Math.sin(h));
  vctx.stroke();
  vctx.lineWidth = 1;
}

function tool() { return document.querySelector("input[name=tool]:checked").value; }

function drawDrag() {
  const [a, b] = [toScreen(drag.from), toScreen(drag.to)];
  const t = tool();
  vctx.strokeStyle = "#c2410c";
  vctx.setLineDash([6, 4]);
  if (t === "kill" || t === "freeze") vctx.strokeRect(a[0], a[1], b[0] - a[0], b[1] - a[1]);
  else if (t === "partition") { vctx.beginPath(); vctx.moveTo(...a); vctx.lineTo(...b); vctx.stroke(); }
  vctx.setLineDash([]);
  if (t === "steer") arrow([...drag.from, Math.atan2(drag.to[1] - drag.from[1], drag.to[0] - drag.from[0])], "#c2410c");
}

function at(e) {
  const r = view.getBoundingClientRect();
  return toWorld((e.clientX - r.left) * view.width / r.width, (e.clientY - r.top) * view.height / r.height);
}
view.addEventListener("pointerdown", (e) => { if (box) { drag = { from: at(e), to: at(e) }; view.setPointerCapture(e.pointerId); } });
view.addEventListener("pointermove", (e) => { if (drag) drag.to = at(e); });
view.addEventListener("pointerup", (e) => {
  if (!drag) return;
  drag.to = at(e);
  const [a, b] = [drag.from, drag.to];
  drag = null;
  const duration = Number($("duration").value);
  const region = [Math.min(a[0], b[0]), Math.min(a[1], b[1]), Math.max(a[0], b[0]), Math.max(a[1], b[1])];
  const t = tool();
  if (t === "kill") act({ action: "kill", region });
  else if (t === "freeze") act({ action: "freeze", region, duration });
  else if (t === "partition") act({ action: "partition", line: [a[0], a[1], b[0], b[1]], duration });
  else if (t === "steer") {
    const heading = Math.hypot(b[0] - a[0], b[1] - a[1]) > 1e-6 ? Math.atan2(b[1] - a[1], b[0] - a[0]) : 0;
    act({ action: "reference", trajectory: { kind: "fixed", position: a, heading } });
  }
});

// ---- the chart -------------------------------------------------------------

function drawChart() {
  const w = chart.width, h = chart.height, pad = 22;
  cctx.clearRect(0, 0, w, h);
  cctx.fillStyle = "#6b7280";
  cctx.font = "12px system-ui, sans-serif";
  cctx.fillText("entering", 8, 14);
  cctx.fillText("coverage", 80, 14);
  cctx.fillStyle = "#2563eb"; cctx.fillRect(60, 6, 14, 3);
  cctx.fillStyle = "#15803d"; cctx.fillRect(140, 6, 14, 3);
  cctx.strokeStyle = "#e5e7eb";
  for (const v of [0, 0.5, 1]) { cctx.beginPath(); cctx.moveTo(0, h - pad / 2 - v * (h - 2 * pad)); cctx.lineTo(w, h - pad / 2 - v * (h - 2 * pad)); cctx.stroke(); }
  if (history.length < 2) return;
  const t1 = history[history.length - 1][0], t0 = Math.max(history[0][0], t1 - 60);
  const x = (t) => (w - 10) * (t - t0) / Math.max(t1 - t0, 1e-9) + 5;
  const y = (v) => h - pad / 2 - v * (h - 2 * pad);
  for (const [k, colour] of [[1, "#2563eb"], [2, "#15803d"]]) {
    cctx.strokeStyle = colour;
    cctx.lineWidth = 2;
    cctx.beginPath();
    history.forEach((p, i) => (i ? cctx.lineTo(x(p[0]), y(p[k])) : cctx.moveTo(x(p[0]), y(p[k]))));
    cctx.stroke();
    cctx.lineWidth = 1;
  }
}

// ---- the grid editor -------------------------------------------------------

let cells = [], side = 16, paint = null;
function resize(n, keep) {
  side = Math.max(4, Math.min(128, n | 0));
  const old = cells;
  cells = Array.from({ length: side }, (_, y) => Array.from({ length: side }, (_, x) => keep && old[y] ? !!old[y][x] : false));
  drawGrid();
}
function drawGrid() {
  const w = cells[0] ? cells[0].length : side, h = cells.length, k = Math.min(grid.width / w, grid.height / h);
  gctx.fillStyle = "#fff";
  gctx.fillRect(0, 0, grid.width, grid.height);
  gctx.fillStyle = "#1d2330";
  cells.forEach((row, y) => row.forEach((b, x) => { if (b) gctx.fillRect(x * k, y * k, k, k); }));
  gctx.strokeStyle = "#e5e7eb";
  for (let i = 0; i <= Math.max(w, h); i++) {
    gctx.beginPath(); gctx.moveTo(i * k, 0); gctx.lineTo(i * k, h * k); gctx.stroke();
    gctx.beginPath(); gctx.moveTo(0, i * k); gctx.lineTo(w * k, i * k); gctx.stroke();
  }
}
function cellAt(e) {
  const r = grid.getBoundingClientRect();
  const w = cells[0].length, h = cells.length, k = Math.min(grid.width / w, grid.height / h);
  const x = Math.floor((e.clientX - r.left) * grid.width / r.width / k), y = Math.floor((e.clientY - r.top) * grid.height / r.height / k);
  return x >= 0 && y >= 0 && x < w && y < h ? [x, y] : null;
}
grid.addEventListener("pointerdown", (e) => {
  const c = cellAt(e);
  if (!c) return;
  paint = !cells[c[1]][c[0]];
  cells[c[1]][c[0]] = paint;
  grid.setPointerCapture(e.pointerId);
  drawGrid();
});
grid.addEventListener("pointermove", (e) => {
  const c = paint !== null && cellAt(e);
  if (c) { cells[c[1]][c[0]] = paint; drawGrid(); }
});
grid.addEventListener("pointerup", () => { paint = null; });
$("clear").onclick = () => resize(Number($("size").value), false);
$("size").onchange = () => resize(Number($("size").value), true);
$("send-shape").onclick = () => {
  // Trim white borders: robots are told the drawing, not the canvas.
  const rows = cells.map((r) => r.map((b) => (b ? "#" : ".")).join(""));
  const used = rows.filter((r) => r.includes("#"));
  if (!used.length) { say("draw a shape first: click cells to make them black", true); return; }
  act({ action: "shape", grid: rows });
};
$("file").onchange = async (e) => {
  const f = e.target.files[0];
  if (!f) return;
  if (f.name.toLowerCase().endsWith(".png")) {
    const img = new Image();
    img.onload = () => {
      const k = Math.max(1, Math.ceil(Math.max(img.width, img.height) / 64));
      const w = Math.ceil(img.width / k), h = Math.ceil(img.height / k);
      const c = document.createElement("canvas");
      c.width = w; c.height = h;
      const x = c.getContext("2d");
      x.drawImage(img, 0, 0, w, h);
      const px = x.getImageData(0, 0, w, h).data;
      cells = Array.from({ length: h }, (_, yy) => Array.from({ length: w }, (_, xx) => {
        const i = 4 * (yy * w + xx);
        return px[i + 3] > 127 && px[i] + px[i + 1] + px[i + 2] < 384;
      }));
      drawGrid();
    };
    img.src = URL.createObjectURL(f);
  } else {
    const lines = (await f.text()).split(/\r?\n/).filter((l) => l.trim() && !l.startsWith(";"));
    const w = Math.max(...lines.map((l) => l.length));
    cells = lines.map((l) => Array.from({ length: w }, (_, x) => l[x] === "#"));
    drawGrid();
  }
};

// ---- buttons ---------------------------------------------------------------

const n = () => Math.max(1, Number($("n").value) | 0);
$("kill").onclick = () => act({ action: "kill", count: n() });
$("add").onclick = () => act({ action: "add", count: n() });
$("freeze").onclick = () => act({ action: "freeze", count: n(), duration: Number($("duration").value) });
$("link").onclick = () => act({ action: "link", percent: 100, drop: Number($("drop").value) / 100, duration: Number($("duration").value) });
$("stop").onclick = () => act({ action: "stop" });

function loop() {
  drawView();
  drawChart();
  requestAnimationFrame(loop);
}
resize(16, false);
refresh().then(connect);
loop();
