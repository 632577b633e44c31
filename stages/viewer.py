"""Browser view of a run: the object with its force map and both chosen grasps, in 3D (issue 8).

Reads   a run folder's run.json (DESIGN §3) and, through its ``stages[].dir``:
        forcemap: forcemap.usda (``forcemap.read_vertex_forces``: points, faces, force; and the
        map's own ``displayColor``) · select: selection.json (baseline and ours: tip_pos_m,
        contact_point_m, contact_force_n, weakest_point_m, t_m, r6d, theta_rad) · the run's ``.hydra/config.yaml``
        (the hand node, to pose the Shadow Hand's collision capsules by MuJoCo forward kinematics)
Writes  ``view.html`` beside run.json: one self-contained page (no network, no CDN, every array
        inlined as base64) with a hand-written canvas-2D z-buffer rasterizer and mouse orbit

Command::

    python -m stages.viewer PATH [PATH ...]   # a run folder, or a sweep folder (every run in it)

The page sets ``<div id="status" data-state="ok">`` once it has drawn the first frame and
``data-state="error"`` with the message if anything failed (what the headless-browser test reads).
"""

from __future__ import annotations

import base64
import html
import json
import sys
from pathlib import Path

import numpy as np

from .multirun import RUN_RECORD
from .store import write_atomically

PAGE = "view.html"
GRASPS = ("baseline", "ours")
GRASP_COLORS = {"baseline": "#ff8c00", "ours": "#00a050"}   # orange / green, as in the notebooks
LEGEND_STOPS = 9                 # colour-bar samples taken from the map's own displayColor
CANVAS_PX = (900, 640)           # default canvas size (width, height), pixels
BOX_EDGES = ((0, 1), (1, 3), (3, 2), (2, 0), (4, 5), (5, 7), (7, 6), (6, 4),
             (0, 4), (1, 5), (2, 6), (3, 7))  # corners indexed by the bits (x, y, z) of ±half


# -- data ------------------------------------------------------------------------------------------
def _b64(array: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode("ascii")


def stage_dir(record: dict, stage: str) -> Path | None:
    for s in record.get("stages") or []:
        if s.get("name") == stage and s.get("dir"):
            return Path(s["dir"])
    return None


def object_surface(forcemap_dir: Path) -> dict:
    """The object as the force map holds it.

    Returns points (V, 3) float64 metres, faces (F, 3) int64, force_n (V,) newtons and
    colors (V, 3) float in [0, 1] (forcemap.usda's displayColor, or a grey ramp when absent).
    """
    from pxr import Usd, UsdGeom

    from .forcemap import GEOM_PATH, read_vertex_forces

    usda = forcemap_dir / "forcemap.usda"
    points, faces, force = read_vertex_forces(usda)
    stage = Usd.Stage.Open(str(usda))  # held: a prim of a released stage reads as empty
    prim = stage.GetPrimAtPath(GEOM_PATH)
    shown = UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor").Get() if prim else None
    colors = np.asarray(shown, dtype=np.float64) if shown is not None else None
    if colors is None or colors.shape != points.shape:
        unit = np.argsort(np.argsort(force)) / max(len(force) - 1, 1)
        colors = np.repeat(unit[:, None], 3, axis=1)
    return {"points": points, "faces": faces, "force_n": force, "colors": colors}


def legend(force_n: np.ndarray, colors: np.ndarray, stops: int = LEGEND_STOPS) -> list[dict]:
    """Colour-bar stops read from the map itself: at log-spaced forces between its min and max,
    the colour of the vertex whose force is nearest. [{force_n, rgb: [0-255]*3}]."""
    positive = force_n[force_n > 0]
    if positive.size == 0:
        return []
    order = np.argsort(force_n)
    targets = np.geomspace(positive.min(), positive.max(), stops)
    at = np.clip(np.searchsorted(force_n[order], targets), 0, len(order) - 1)
    return [{"force_n": float(t), "rgb": [int(round(255 * c)) for c in colors[order[i]]]}
            for t, i in zip(targets, at)]


def hand_segments(hand_cfg, t_m, r6d, theta_rad) -> dict:
    """The Shadow Hand at grasp g posed by MuJoCo: its capsule geoms as segments and its boxes as
    edges, in the object frame (metres).

    Returns {"capsules": [[x0, y0, z0, x1, y1, z1, radius], ...], "edges": [[x0..z1], ...]}.
    """
    import mujoco

    from .shadow_hand import hand_spec, set_grasp

    model = hand_spec(hand_cfg).compile()
    data = mujoco.MjData(model)
    set_grasp(model, data, t_m, r6d, theta_rad)
    capsules, edges = [], []
    corners = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)]) * 2.0 - 1.0
    for g in range(model.ngeom):
        centre, axes = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
        size = model.geom_size[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            half = axes[:, 2] * size[1]
            capsules.append([*(centre - half), *(centre + half), float(size[0])])
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            pts = centre + (corners * size) @ axes.T
            edges += [[*pts[a], *pts[b]] for a, b in BOX_EDGES]
    return {"capsules": np.round(capsules, 6).tolist(), "edges": np.round(edges, 6).tolist()}


def grasp_view(pick: dict | None, hand_cfg) -> dict | None:
    """What the page draws of one pick: fingertips, contacts with their F*, the posed hand."""
    if not pick:
        return None
    view = {k: pick.get(k) for k in ("index", "zone", "f_min_n", "weakest_contact", "weakest_point_m",
                                     "fingers", "tip_pos_m", "contact_point_m", "contact_force_n", "t_m")}
    view["hand"] = None
    if hand_cfg is not None and all(pick.get(k) is not None for k in ("t_m", "r6d", "theta_rad")):
        view["hand"] = hand_segments(hand_cfg, pick["t_m"], pick["r6d"], pick["theta_rad"])
    return view


def run_hand_config(run_dir: Path):
    """The ``hand`` node of the run's saved config (Hydra's .hydra/config.yaml), or None."""
    from omegaconf import OmegaConf

    saved = run_dir / ".hydra" / "config.yaml"
    if not saved.is_file():
        return None
    return OmegaConf.load(saved).get("hand")


def page_data(run_dir: Path) -> dict:
    """Everything the page shows, for one run folder (arrays base64-encoded)."""
    record = json.loads((run_dir / RUN_RECORD).read_text())
    forcemap_dir = stage_dir(record, "forcemap")
    if forcemap_dir is None:
        raise ValueError(f"{run_dir / RUN_RECORD}: the run has no forcemap stage")
    surface = object_surface(forcemap_dir)
    selection_dir = stage_dir(record, "select")
    selection = (json.loads((selection_dir / "selection.json").read_text())
                 if selection_dir and (selection_dir / "selection.json").is_file() else {})
    hand_cfg = run_hand_config(run_dir)
    grip = (record.get("result") or {}).get("grip") or {}
    return {
        "title": _title(record),
        "task": record.get("task"),
        "zones": (record.get("result") or {}).get("forcemap", {}).get("zones", {}),
        "grip": {k: grip.get(k) for k in ("grasp", "condition", "lambda", "margin", "violations",
                                          "held", "success", "finger_peak_force_n")} if grip else None,
        "n_vertices": int(len(surface["points"])), "n_faces": int(len(surface["faces"])),
        "points_b64": _b64(surface["points"], np.float32),
        "faces_b64": _b64(surface["faces"], np.uint32),
        "colors_b64": _b64(np.round(np.clip(surface["colors"], 0, 1) * 255), np.uint8),
        "legend": legend(surface["force_n"], surface["colors"]),
        "grasps": {name: grasp_view(selection.get(name), hand_cfg) for name in GRASPS},
        "grasp_colors": GRASP_COLORS,
    }


def _title(record: dict) -> str:
    task = record.get("task") or {}
    return (f"GraspSense — {task.get('object', '?')}, {task.get('action', '?')}, "
            f"{task.get('mode', '?')} (λ {task.get('lambda', '?')})")


# -- the page ---------------------------------------------------------------------------------------
def render_html(data: dict) -> str:
    """The self-contained page for ``page_data``'s dict."""
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    width, height = CANVAS_PX
    return (_TEMPLATE.replace("__TITLE__", html.escape(data["title"]))
            .replace("__WIDTH__", str(width)).replace("__HEIGHT__", str(height))
            .replace("__DATA__", payload))


def write_page(run_dir: Path) -> Path:
    """Write ``view.html`` into a run folder; return its path."""
    run_dir = Path(run_dir)
    target = run_dir / PAGE
    text = render_html(page_data(run_dir))
    write_atomically(target, lambda tmp: tmp.write_text(text))
    return target


def write_pages(folder: Path, skipped: list | None = None) -> list[Path]:
    """A page for every successful run under ``folder`` with a force map (a run or a sweep folder).
    ``skipped`` collects one line per run record that gets no page, and why."""
    folder = Path(folder)
    pages, skipped = [], skipped if skipped is not None else []
    for record_path in sorted(folder.rglob(RUN_RECORD)):
        try:
            record = json.loads(record_path.read_text())
        except (OSError, ValueError) as exc:
            skipped.append(f"{record_path}: unreadable run record ({exc})")
            continue
        if record.get("error") or stage_dir(record, "forcemap") is None:
            skipped.append(f"{record_path}: no force map in this run (a failed run, or until= before forcemap)")
            continue
        try:
            pages.append(write_page(record_path.parent))
        except Exception as exc:  # noqa: BLE001 - e.g. its artifacts removed by stages.clean
            skipped.append(f"{record_path}: its artifacts cannot be read ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0] if str(exc) else ''}); rerun it")
    return pages


def main(argv: list[str] | None = None) -> int:
    """Pages for the runs under each folder; exit 2 when a folder is missing or yields none."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m stages.viewer",
                                     description="Write view.html, a 3D view of the force map and the "
                                                 "picks, beside each run.json under the folders.")
    parser.add_argument("folders", nargs="+", metavar="RUN_OR_SWEEP_DIR")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv).folders
    status = 0
    for arg in args:
        folder = Path(arg)
        if not folder.is_dir():
            print(f"error: {arg}: no such folder (expected a run or sweep folder)", file=sys.stderr)
            return 2
        skipped: list[str] = []
        pages = write_pages(folder, skipped)
        for page in pages:
            print(page)
        for line in skipped:
            print(f"skipped: {line}", file=sys.stderr)
        if not pages:
            print(f"error: {arg}: no run with a force map to view (expected run.json files of runs "
                  "that reached forcemap)", file=sys.stderr)
            status = 2
    return status


_TEMPLATE = r"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
 body { font: 14px/1.4 system-ui, sans-serif; margin: 12px; color: #222; }
 #wrap { display: flex; gap: 16px; align-items: flex-start; }
 canvas { border: 1px solid #ccc; cursor: grab; background: #fff; }
 #side { max-width: 360px; } table { border-collapse: collapse; } td, th { padding: 1px 6px; }
 .sw { display: inline-block; width: 12px; height: 12px; vertical-align: middle; }
 #bar { height: 14px; width: 300px; border: 1px solid #999; }
</style></head>
<body>
<h3>__TITLE__</h3>
<div id="wrap">
 <canvas id="view" width="__WIDTH__" height="__HEIGHT__"></canvas>
 <div id="side">
  <div>drag: orbit · wheel: zoom · double-click: reset</div>
  <div><label><input type="checkbox" id="show_baseline" checked> <span class="sw" id="sw_baseline"></span> baseline</label>
   <label><input type="checkbox" id="show_ours" checked> <span class="sw" id="sw_ours"></span> ours</label>
   <label><input type="checkbox" id="show_hand" checked> hand</label></div>
  <p>admissible force (log scale): <br><canvas id="bar" width="300" height="14"></canvas><br>
   <span id="bar_lo"></span> N <span style="float:right"><span id="bar_hi"></span> N</span></p>
  <div id="info"></div>
  <div id="status" data-state="pending">drawing…</div>
 </div>
</div>
<script id="data" type="application/json">__DATA__</script>
<script>
"use strict";
const statusEl = document.getElementById("status");
function fail(msg) { statusEl.dataset.state = "error"; statusEl.textContent = "error: " + msg; }
window.addEventListener("error", e => fail(e.message));
try {
const D = JSON.parse(document.getElementById("data").textContent);
function decode(b64, Type) {
  const bin = atob(b64), bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new Type(bytes.buffer);
}
const P = decode(D.points_b64, Float32Array), F = decode(D.faces_b64, Uint32Array);
const C = decode(D.colors_b64, Uint8Array), nV = D.n_vertices, nF = D.n_faces;
// centre and scale of the object (object frame: z up)
let lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
for (let i = 0; i < nV; i++) for (let k = 0; k < 3; k++) {
  const v = P[3 * i + k]; if (v < lo[k]) lo[k] = v; if (v > hi[k]) hi[k] = v; }
const centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])];
const radius = 0.5 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
// vertex normals (area-weighted face normals) for Lambert shading
const N = new Float32Array(3 * nV);
for (let f = 0; f < nF; f++) {
  const a = 3 * F[3 * f], b = 3 * F[3 * f + 1], c = 3 * F[3 * f + 2];
  const ux = P[b] - P[a], uy = P[b + 1] - P[a + 1], uz = P[b + 2] - P[a + 2];
  const vx = P[c] - P[a], vy = P[c + 1] - P[a + 1], vz = P[c + 2] - P[a + 2];
  const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
  for (const j of [a, b, c]) { N[j] += nx; N[j + 1] += ny; N[j + 2] += nz; }
}
for (let i = 0; i < nV; i++) {
  const l = Math.hypot(N[3 * i], N[3 * i + 1], N[3 * i + 2]) || 1;
  N[3 * i] /= l; N[3 * i + 1] /= l; N[3 * i + 2] /= l; }
const canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
const W = canvas.width, H = canvas.height;
const image = ctx.createImageData(W, H), zbuf = new Float32Array(W * H);
const view = { yaw: -0.6, pitch: 0.35, zoom: 1.0 };
const home = Object.assign({}, view);
const S = new Float32Array(3 * nV), shade = new Float32Array(nV);
let R = null;
function camera() {   // rotation object -> camera (x right, y down, z into the screen)
  const cy = Math.cos(view.yaw), sy = Math.sin(view.yaw), cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
  return [[cy, sy, 0], [sy * sp, -cy * sp, -cp], [-sy * cp, cy * cp, -sp]];
}
const dist = 3.0;   // camera distance from the centre, in object radii (mild perspective)
function project(x, y, z, out, o) {
  const px = x - centre[0], py = y - centre[1], pz = z - centre[2];
  const cx = R[0][0] * px + R[0][1] * py + R[0][2] * pz;
  const cy = R[1][0] * px + R[1][1] * py + R[1][2] * pz;
  const cz = R[2][0] * px + R[2][1] * py + R[2][2] * pz + dist * radius;
  // focal scale: at zoom 1 the object's bounding sphere fills 90% of the canvas's shorter side
  const f = view.zoom * 0.9 * Math.min(W, H) / (2 * radius) * (dist - 1) * radius / Math.max(cz, 1e-9);
  out[o] = W / 2 + f * cx; out[o + 1] = H / 2 + f * cy; out[o + 2] = cz;
  return f;
}
function rasterize() {
  const px = image.data; px.fill(255); zbuf.fill(Infinity);
  for (let i = 0; i < nV; i++) {
    project(P[3 * i], P[3 * i + 1], P[3 * i + 2], S, 3 * i);
    const d = R[2][0] * N[3 * i] + R[2][1] * N[3 * i + 1] + R[2][2] * N[3 * i + 2];
    shade[i] = 0.35 + 0.65 * Math.abs(d);   // ambient 0.35 + headlight; both sides of a wall lit
  }
  let drawn = 0;
  for (let f = 0; f < nF; f++) {
    const a = F[3 * f], b = F[3 * f + 1], c = F[3 * f + 2];
    const ax = S[3 * a], ay = S[3 * a + 1], az = S[3 * a + 2];
    const bx = S[3 * b], by = S[3 * b + 1], bz = S[3 * b + 2];
    const cx = S[3 * c], cy = S[3 * c + 1], cz = S[3 * c + 2];
    const area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
    if (area === 0) continue;
    const x0 = Math.max(0, Math.floor(Math.min(ax, bx, cx))), x1 = Math.min(W - 1, Math.ceil(Math.max(ax, bx, cx)));
    const y0 = Math.max(0, Math.floor(Math.min(ay, by, cy))), y1 = Math.min(H - 1, Math.ceil(Math.max(ay, by, cy)));
    if (x0 > x1 || y0 > y1) continue;
    drawn++;
    const inv = 1 / area;
    for (let y = y0; y <= y1; y++) {
      for (let x = x0; x <= x1; x++) {
        const sx = x + 0.5, sy = y + 0.5;
        const w0 = ((bx - sx) * (cy - sy) - (by - sy) * (cx - sx)) * inv;
        const w1 = ((cx - sx) * (ay - sy) - (cy - sy) * (ax - sx)) * inv;
        const w2 = 1 - w0 - w1;
        if (w0 < 0 || w1 < 0 || w2 < 0) continue;
        const z = w0 * az + w1 * bz + w2 * cz, k = y * W + x;
        if (z >= zbuf[k]) continue;
        zbuf[k] = z;
        const s = w0 * shade[a] + w1 * shade[b] + w2 * shade[c], o = 4 * k;
        px[o] = s * (w0 * C[3 * a] + w1 * C[3 * b] + w2 * C[3 * c]);
        px[o + 1] = s * (w0 * C[3 * a + 1] + w1 * C[3 * b + 1] + w2 * C[3 * c + 1]);
        px[o + 2] = s * (w0 * C[3 * a + 2] + w1 * C[3 * b + 2] + w2 * C[3 * c + 2]);
      }
    }
  }
  ctx.putImageData(image, 0, 0);
  return drawn;
}
function hidden(q) {   // a projected point behind the surface (depth test against the z-buffer)
  const x = Math.round(q[0]), y = Math.round(q[1]);
  return x >= 0 && y >= 0 && x < W && y < H && zbuf[y * W + x] < q[2] - 1e-4 * radius;
}
function segment(p0, p1, width, color) {
  const a = new Float32Array(3), b = new Float32Array(3);
  const fa = project(p0[0], p0[1], p0[2], a, 0), fb = project(p1[0], p1[1], p1[2], b, 0);
  ctx.globalAlpha = hidden(a) && hidden(b) ? 0.3 : 0.85;
  ctx.strokeStyle = color; ctx.lineCap = "round";
  ctx.lineWidth = Math.max(1, width * 0.5 * (fa + fb));
  ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
}
function dot(p, r, color, label) {
  const q = new Float32Array(3); project(p[0], p[1], p[2], q, 0);
  ctx.globalAlpha = hidden(q) ? 0.35 : 1.0;
  ctx.fillStyle = color; ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
  ctx.beginPath(); ctx.arc(q[0], q[1], r, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
  if (label) { ctx.fillStyle = "#000"; ctx.fillText(label, q[0] + r + 2, q[1] - r); }
}
function ring(p, r, color, label, side) {
  const q = new Float32Array(3); project(p[0], p[1], p[2], q, 0);
  ctx.globalAlpha = hidden(q) ? 0.35 : 1.0;
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 5;   // a white halo: visible on the map and the hand
  ctx.beginPath(); ctx.arc(q[0], q[1], r, 0, 2 * Math.PI); ctx.stroke();
  ctx.strokeStyle = color; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.arc(q[0], q[1], r, 0, 2 * Math.PI); ctx.stroke();
  ctx.fillStyle = color; ctx.fillText(label, q[0] - r, side > 0 ? q[1] + r + 11 : q[1] - r - 4);
}
function overlays() {
  for (const name of ["baseline", "ours"]) {
    const g = D.grasps[name];
    if (!g || !document.getElementById("show_" + name).checked) continue;
    const color = D.grasp_colors[name];
    if (g.hand && document.getElementById("show_hand").checked) {
      for (const c of g.hand.capsules) segment(c.slice(0, 3), c.slice(3, 6), 2 * c[6], color);
      for (const e of g.hand.edges) segment(e.slice(0, 3), e.slice(3, 6), 0.001, color);
    }
    (g.tip_pos_m || []).forEach((p, k) => dot(p, 5, color, (g.fingers || [])[k]));
    (g.contact_point_m || []).forEach(p => { if (p) dot(p, 3, "#fff"); });
    // the weakest contact (a fingertip's, or a phalanx or palm contact of the validation's squeeze)
    if (g.weakest_point_m)   // the two picks' labels on either side, should they share the point
      ring(g.weakest_point_m, 9, "#000", name + " weakest: " + g.weakest_contact, name === "ours" ? 1 : -1);
  }
  ctx.globalAlpha = 1.0;
}
let pending = false;
function draw() {
  R = camera();
  const t0 = performance.now(), drawn = rasterize();
  overlays();
  statusEl.dataset.state = "ok";
  statusEl.dataset.triangles = String(drawn);
  statusEl.textContent = "ok: " + nF + " triangles (" + drawn + " on screen) in " +
    Math.round(performance.now() - t0) + " ms";
}
function redraw() { if (!pending) { pending = true; requestAnimationFrame(() => { pending = false; draw(); }); } }
// mouse orbit
let drag = null;
canvas.addEventListener("mousedown", e => { drag = [e.clientX, e.clientY]; canvas.style.cursor = "grabbing"; });
window.addEventListener("mouseup", () => { drag = null; canvas.style.cursor = "grab"; });
window.addEventListener("mousemove", e => {
  if (!drag) return;
  view.yaw += 0.01 * (e.clientX - drag[0]);
  view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + 0.01 * (e.clientY - drag[1])));
  drag = [e.clientX, e.clientY]; redraw();
});
canvas.addEventListener("wheel", e => { e.preventDefault(); view.zoom *= Math.exp(-0.001 * e.deltaY); redraw(); }, { passive: false });
canvas.addEventListener("dblclick", () => { Object.assign(view, home); redraw(); });
for (const id of ["show_baseline", "show_ours", "show_hand"]) document.getElementById(id).addEventListener("change", redraw);
// legend, swatches and the side table
const bar = document.getElementById("bar"), bctx = bar.getContext("2d");
const grad = bctx.createLinearGradient(0, 0, bar.width, 0);
D.legend.forEach((s, i) => grad.addColorStop(i / Math.max(D.legend.length - 1, 1), "rgb(" + s.rgb.join(",") + ")"));
bctx.fillStyle = grad; bctx.fillRect(0, 0, bar.width, bar.height);
const fmt = v => (v === null || v === undefined) ? "–" : (typeof v === "number" ? Number(v.toPrecision(3)).toString() : String(v));
if (D.legend.length) { document.getElementById("bar_lo").textContent = fmt(D.legend[0].force_n);
  document.getElementById("bar_hi").textContent = fmt(D.legend[D.legend.length - 1].force_n); }
for (const name of ["baseline", "ours"]) document.getElementById("sw_" + name).style.background = D.grasp_colors[name];
let rows = "<table><tr><th></th><th>zone</th><th>F*<sub>min</sub> [N]</th><th>weakest</th></tr>";
for (const name of ["baseline", "ours"]) { const g = D.grasps[name];
  rows += "<tr><td>" + name + "</td><td>" + fmt(g && g.zone) + "</td><td>" + fmt(g && g.f_min_n) +
          "</td><td>" + fmt(g && g.weakest_contact) + "</td></tr>"; }
rows += "</table><p>zones (median force [N]): " + Object.entries(D.zones).map(([z, v]) => z + " " + fmt(v.force_n)).join(", ") + "</p>";
if (D.grip) rows += "<p>grip: " + D.grip.grasp + ", " + D.grip.condition + ", margin " + fmt(D.grip.margin) +
  ", violations " + fmt(D.grip.violations) + ", held " + fmt(D.grip.held) + ", success " + fmt(D.grip.success) + "</p>";
const info = document.getElementById("info"); info.innerHTML = rows;
draw();
} catch (err) { fail(err && err.message ? err.message : String(err)); }
</script>
</body></html>
"""


if __name__ == "__main__":
    sys.exit(main())
