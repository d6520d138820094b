"""Third round on the axis tilt's scatter: does the edge's profile (the first threshold crossing) explain it?

The inner circle's centre against the rim's scatters 15-25 um per component on a textured panel (5 um with no
texture), and the tilt needs about 7 um (docs/standoff.md). The hypothesis: a pixel fires its first event of an edge
when its log intensity has moved one threshold from its reference, at a distance ``delta`` ahead of the edge's
centre along the flow that depends on the local step (the two sides' radiance), the pixel's threshold and where its
reference sat before the edge (the texture's drift since it was last released). If the texture moves ``delta``
stretch by stretch, moving each edge event back by its predicted ``delta`` brings the centres together. This script

1. measures what the events say about the local step: the sum of a pixel's polarities across each edge stretch
   (direct integration of ``p theta`` along the pixel's path under the known translation);
2. predicts ``delta`` for every edge event with the model of the simulator's pixel
   (:func:`countersink.simulation.first_crossing.first_crossing_px`), fed with what the events say (step 1), or
   with the simulator's truth (an oracle: the rendered radiance either side of each stretch, each pixel's drawn
   threshold, its reference from its previous event), or with the levels an intensity frame would give (the
   rendered frame with read noise; the pixel's previous event from the events), moves each event along its edge's
   radius and refits the two centres with :func:`countersink.perpendicularity.measure_axis_tilt`;
3. prints, per variant, the across-sweep rms and the along-sweep mean and sd of the perpendicular reference holes'
   offsets (inner centre minus rim centre, um); with ``--tilted-dev`` and ``--held-out`` also the tilt errors of
   the tilted line (``tilt_bias.TEST_TILTS``) on the reference's part and seeds, and on the held-out part 6,
   seeds 11-12, each variant with its bias calibrated on the reference holes.

The oracle variants bound the method: a correction from the events can be no better than one from the truth it
would estimate. Sweeps are ``benchmarks/tilt_bias.py``'s (same cache and keys), 0.5 m/s; ``--no-texture`` takes
the seed-1 sweep of the reference line with no texture and no scratches. The profile's spread is the renderer's
footprint ``sqrt(1/12 + psf^2)`` (``Appearance.psf_sigma_px`` 0.3: the pixel's aperture and the lens) and, for
comparison, ``scales.edge_width_px / sqrt 12`` (the warped event cloud's width); the thresholds, low-pass, dark
level and refractory period are ``DvsParameters``' defaults, which the simulated sweeps use. Run
``python benchmarks/edge_profile_tilt.py --tilted-dev --held-out`` (about 5 min; the first run simulates).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import tilt_bias as tb  # noqa: E402

import countersink.measure as measure_module  # noqa: E402
import countersink.pipeline as pipeline_module  # noqa: E402
from countersink.calibration import TiltBias, estimate_tilt_bias  # noqa: E402
from countersink.camera import default_camera  # noqa: E402
from countersink.fitting import fit_circle  # noqa: E402
from countersink.perpendicularity import AxisTilt, measure_axis_tilt  # noqa: E402
from countersink.scales import edge_width_px  # noqa: E402
from countersink.simulation import Appearance  # noqa: E402
from countersink.simulation.dvs import DvsParameters  # noqa: E402
from countersink.simulation.first_crossing import first_crossing_px  # noqa: E402
from countersink.simulation.scene import build_scene, render_image  # noqa: E402
from countersink.simulation.sweep import _roi_rows, draw_true_holes, sweep_trajectory  # noqa: E402

SAMPLE_PX = 2.5
"""Radial distance either side of an edge at which its two sides' radiance is read, px: beyond the optics' blur
(``sqrt(1/12 + psf^2)`` = 0.42 px, 6 sigma) and inside the annulus between the edges (about 10 px wide)."""


FRAME_NOISE_LOG = (0.01, 0.03)
"""Read noise of an intensity frame, log units per pixel, for the variants that take the levels from a frame: 1 %
and 3 % of the signal (a DAVIS346's APS, 56.7 dB of dynamic range, is about 0.15 % of full scale at the read-noise
floor; 1-3 % stands for shot noise and an exposure's motion blur of the texture, not modelled)."""


HELD_OUT_VARIANTS = (
    "events: step theta |sum p|",
    "oracle: step + threshold + reference",
    "frame, read noise 0.01: reference + step",
)
"""The variants run on the held-out part besides the shipped fit (with the optics' sigma): the events' own step (the
method the round set out to test), the oracle (its bound) and a frame's levels with 1 % read noise."""


class _Sweep:
    """One cached sweep with what the oracle needs: the scene, the trajectory, the pixels' drawn thresholds."""

    def __init__(self, cache: Path, wp, tilts, speed: float, seed: int, part_seed: int, texture: bool = True):
        self.events, self.v, self.z, self.truth = tb.sweep(cache, wp, tilts, speed, seed, part_seed, texture=texture)
        self.cfg = tb.sweep_config(wp, tilts, speed, seed, part_seed, texture)
        app = self.cfg.appearance
        # the simulator's draws, in its order (countersink.simulation.sweep.simulate_sweep)
        rng = np.random.default_rng(seed)
        _, rng_traj, rng_scene, rng_pix, _, _ = rng.spawn(6)
        holes = draw_true_holes(wp, np.random.default_rng(part_seed), self.cfg.scatter)
        self.traj = sweep_trajectory(self.cfg, rng_traj)
        self.scene = build_scene(holes, app, rng_scene, self.cfg.tilts_for(holes) if self.cfg.hole_tilts else None)
        self.blank = replace(self.scene, texture=np.ones_like(self.scene.texture))
        r0, r1 = _roi_rows(self.cfg, self.traj, holes)
        p = self.cfg.dvs
        shape = (r1 - r0, self.cfg.camera.width_px)
        self.r0 = r0
        self.thr_on = np.maximum(rng_pix.normal(p.theta_on, p.theta_sigma, shape), 0.01)
        self.thr_off = np.maximum(rng_pix.normal(p.theta_off, p.theta_sigma, shape), 0.01)
        cam = self.cfg.camera
        vv, uu = np.mgrid[0 : cam.height_px, 0 : cam.width_px]
        self.rays = np.ascontiguousarray(cam.pixel_rays(uu, vv).reshape(cam.height_px, cam.width_px, 3))
        ev = self.events
        self._key = ev["y"].astype(np.int64) * 4096 + ev["x"].astype(np.int64)
        self._order = np.lexsort((ev["t"], self._key))
        self._sorted = self._key[self._order] * (1 << 40) + ev["t"][self._order]

    def frames(self, t_us: float) -> tuple[np.ndarray, np.ndarray]:
        """Radiance at ``t_us`` over the whole sensor, with the texture and without it (the shading alone)."""
        pos, rm = self.traj.poses_at(np.array([t_us]))
        f = self.cfg.camera.focal_px
        return render_image(self.scene, pos[0], rm[0], self.rays, f), render_image(
            self.blank, pos[0], rm[0], self.rays, f
        )

    def previous_event(self, x: np.ndarray, y: np.ndarray, t_us: np.ndarray) -> np.ndarray:
        """Time of each pixel's event before ``t_us`` (us), NaN where it has none."""
        q = (y.astype(np.int64) * 4096 + x.astype(np.int64)) * (1 << 40) + t_us.astype(np.int64)
        i = np.searchsorted(self._sorted, q, side="left") - 1
        ok = (i >= 0) & ((self._sorted[np.maximum(i, 0)] >> 40) == (q >> 40))
        out = np.full(x.shape, np.nan)
        out[ok] = self.events["t"][self._order[i[ok]]]
        return out


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = img.shape
    x = np.clip(x, 0, w - 1.001)
    y = np.clip(y, 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    return (
        img[y0, x0] * (1 - fx) * (1 - fy)
        + img[y0, x0 + 1] * fx * (1 - fy)
        + img[y0 + 1, x0] * (1 - fx) * fy
        + img[y0 + 1, x0 + 1] * fx * fy
    )


def _capture(sw: _Sweep) -> list[dict]:
    """Each perpendicular hole's call of measure_axis_tilt in the pipeline (bias 0): its inputs and raw offset."""
    calls = []
    orig, orig_cand = measure_module.measure_axis_tilt, pipeline_module.measure_candidate
    t_fit = [math.nan]

    def wrap(*a, **k):
        res = orig(*a, **k)
        calls.append((a, k, res, t_fit[0]))
        return res

    def wrap_cand(cand, *a, **k):
        t_fit[0] = float(cand.t_ref_us)  # the instant the candidate's points are warped to
        return orig_cand(cand, *a, **k)

    measure_module.measure_axis_tilt, pipeline_module.measure_candidate = wrap, wrap_cand
    try:
        rows = tb.inspect(sw.events, sw.v, sw.z, sw.truth, 0.0, 0.0)
    finally:
        measure_module.measure_axis_tilt, pipeline_module.measure_candidate = orig, orig_cand
    by_tilt = {round(c[2].tilt_deg, 12): c for c in calls if math.isfinite(c[2].tilt_deg)}
    truth = {t["hole_id"]: t for t in sw.truth["holes"]}
    out = []
    for r in rows:
        if r["found"] and round(r["tilt"], 12) in by_tilt:
            a, k, res, t_f = by_tilt[round(r["tilt"], 12)]
            out.append(
                {"args": a, "kwargs": k, "raw": np.array(res.offset_mm), "truth": truth[r["hole_id"]], "t_fit_us": t_f}
            )
    return out


def _edge_circles(pts: np.ndarray, pol: np.ndarray, hole: dict) -> tuple[np.ndarray, np.ndarray]:
    """Each edge's own circle ``(h, k, R)``, px, as :func:`measure_axis_tilt` finds it (two passes from the concentric
    fit, the inner edge from its ON events), without the re-warp to each edge's depth (a fraction of a pixel)."""
    _, _, _, _, c, r_in, r_out = hole["args"]
    w = float(hole["kwargs"]["edge_width_px"])
    mid = 0.5 * (r_in + r_out)
    out = []
    for sel_pts, lo, hi, r0 in ((pts, mid, r_out + w, r_out), (pts[pol > 0], r_in - w, mid, r_in)):
        fit = (r0, float(c[0]), float(c[1]))
        for _ in range(2):
            d = np.hypot(sel_pts[:, 0] - fit[1], sel_pts[:, 1] - fit[2])
            f = fit_circle(sel_pts[(d >= lo) & (d <= hi)], loss="huber", residual="geometric", init=fit)
            fit = (f.R_px, f.h_px, f.k_px)
            lo, hi = f.R_px - w, f.R_px + w
        out.append(np.array([fit[1], fit[2], fit[0]]))
    return out[0], out[1]


def _corrections(sw: _Sweep, hole: dict, dvs: DvsParameters, sigma_px: float) -> dict[str, np.ndarray]:
    """Each variant's displacement of every event of the hole, px (N, 2): subtracted from the event; 0 where the
    event is on neither edge. Each edge's events are taken about its own circle (a tilted hole's are not
    concentric), and each event is moved along that circle's radius."""
    pts, pol, dt, flow, c, r_in, r_out = hole["args"]
    pts = np.asarray(pts, dtype=np.float64)
    flow = np.asarray(flow, dtype=np.float64)
    speed = float(np.hypot(*flow))
    u_hat = flow / speed
    circ_o, circ_i = _edge_circles(pts, np.asarray(pol), hole)
    w = 0.5 * edge_width_px(speed) + 1.0
    d_o = np.hypot(pts[:, 0] - circ_o[0], pts[:, 1] - circ_o[1])
    d_i = np.hypot(pts[:, 0] - circ_i[0], pts[:, 1] - circ_i[1])
    rim = np.abs(d_o - circ_o[2]) <= w
    inner = (np.abs(d_i - circ_i[2]) <= w) & ~rim
    edge = rim | inner
    centre = np.where(rim[:, None], circ_o[:2], circ_i[:2])
    r_e = np.where(rim, circ_o[2], circ_i[2])
    rad = pts - centre
    dist = np.hypot(*rad.T)
    n_hat = rad / dist[:, None]
    cos_psi = n_hat @ u_hat
    leading = cos_psi > 0  # the side of the hole that reaches a pixel first: outside -> inside
    # -- what the events say: the sum of each pixel's polarities across each edge stretch (direct integration)
    raw_px = np.round(pts + np.outer(dt, flow)).astype(np.int64)
    key = (raw_px[:, 1] * 4096 + raw_px[:, 0]) * 4 + rim * 2 + leading
    _, inv = np.unique(key, return_inverse=True)
    n_ev = np.bincount(inv)[inv]
    sum_p = np.bincount(inv, weights=pol.astype(np.float64))[inv]
    # -- the truth: radiance either side of each event's stretch, at the crossing instant
    t_c = hole["truth"]["t_center_us"]
    frame, shade = sw.frames(t_c)
    # the events' warped frame (t_fit) against the rendered one (t_c): features move with the flow
    t_fit = hole["t_fit_us"]
    shift = flow * (t_c - t_fit) * 1e-6  # frame position = warped position + shift
    fp_out = pts + shift + n_hat * (r_e - dist + SAMPLE_PX)[:, None]
    fp_in = pts + shift + n_hat * (r_e - dist - SAMPLE_PX)[:, None]
    i_out = _bilinear(frame, fp_out[:, 0], fp_out[:, 1])
    i_in = _bilinear(frame, fp_in[:, 0], fp_in[:, 1])
    i_from = np.where(leading, i_out, i_in)
    i_to = np.where(leading, i_in, i_out)
    v_n = speed * np.maximum(np.abs(cos_psi), 0.05)
    # the pixel's drawn threshold for this event's polarity
    iy = np.clip(raw_px[:, 1] - sw.r0, 0, sw.thr_on.shape[0] - 1)
    ix = np.clip(raw_px[:, 0], 0, sw.thr_on.shape[1] - 1)
    thr = np.where(pol > 0, sw.thr_on[iy, ix], sw.thr_off[iy, ix])
    # the pixel's reference before the edge: its level where it was last released (previous event + refractory),
    # against its level just outside the edge (the texture's drift between, the shading alone divided out)
    t_ev = t_fit + dt.astype(np.float64) * 1e6
    t_prev = sw.previous_event(raw_px[:, 0], raw_px[:, 1], np.round(t_ev) - 50)
    rel = t_prev + dvs.refractory_s * 1e6
    fp_rel = raw_px - np.outer((rel - t_c) * 1e-6, flow)
    l_tex = np.log(frame + dvs.dark_level) - np.log(shade + dvs.dark_level)
    ok_rel = np.isfinite(rel) & (fp_rel[:, 0] > 1) & (fp_rel[:, 0] < frame.shape[1] - 2)
    ok_rel &= (fp_rel[:, 1] > 1) & (fp_rel[:, 1] < frame.shape[0] - 2)
    l_rel = _bilinear(l_tex, np.nan_to_num(fp_rel[:, 0]), np.nan_to_num(fp_rel[:, 1]))
    fp_base = np.where(leading[:, None], fp_out, fp_in)
    l_base = _bilinear(l_tex, fp_base[:, 0], fp_base[:, 1])
    # r = level before the edge - reference; OFF needs theta + r, ON theta - r (only where the previous release
    # was on the panel: a reference set inside another hole is not the texture's)
    r = np.where(ok_rel & (np.abs(l_rel) < 1.0), l_base - l_rel, 0.0)
    need_ref = np.maximum(thr - np.sign(i_to - i_from) * r, 0.01)
    theta = 0.5 * (dvs.theta_on + dvs.theta_off)
    sgn = np.sign(i_to - i_from)  # +1: ON (the pixel brightens), -1: OFF
    n = pts.shape[0]
    # the hole's median step per edge and side: what remains when the stretches' own steps are not known
    med_from, med_to = np.empty(n), np.empty(n)
    for g in (rim & leading, rim & ~leading, inner & leading, inner & ~leading):
        if g.any():
            med_from[g], med_to[g] = np.median(i_from[g]), np.median(i_to[g])
    variants = {
        # the events' own step: theta x the pixel's |sum p| across the stretch (the level before it: any, 1)
        "events: step theta |sum p|": (
            np.ones(n),
            np.exp(-np.sign(i_from - i_to) * theta * np.abs(sum_p)),
            np.full(n, theta),
        ),
        "oracle: local step": (i_from, i_to, np.full(n, theta)),
        "oracle: step + pixel threshold": (i_from, i_to, thr),
        "oracle: step + threshold + reference": (i_from, i_to, need_ref),
        "frame: reference, median step, nominal theta": (med_from, med_to, np.maximum(theta - sgn * r, 0.01)),
        "frame: reference + step, nominal theta": (i_from, i_to, np.maximum(theta - sgn * r, 0.01)),
    }
    # a frame's read noise (log units per frame pixel; the step's two samples and the reference's two levels)
    rng = np.random.default_rng(0)
    for s_log in FRAME_NOISE_LOG:
        a = i_from * np.exp(s_log * rng.standard_normal(n))
        b = i_to * np.exp(s_log * rng.standard_normal(n))
        r_n = np.where(r != 0.0, r + s_log * math.sqrt(2.0) * rng.standard_normal(n), 0.0)
        variants[f"frame, read noise {s_log:g}: reference + step"] = (a, b, np.maximum(theta - sgn * r_n, 0.01))
    out = {}
    for name, (a, b, need) in variants.items():
        delta = first_crossing_px(a[edge], b[edge], need[edge], sigma_px, v_n[edge], dvs)
        shift_r = np.zeros(pts.shape[0])
        d_ok = np.where(np.isfinite(delta), delta, np.nanmedian(delta))
        # the event sits delta ahead along the flow: its radial part is delta sign(cos psi)
        shift_r[edge] = d_ok * np.sign(cos_psi[edge])
        out[name] = n_hat * shift_r[:, None]
    out["_stats"] = {
        "n_ev": n_ev[edge],
        "sum_p": sum_p[edge],
        "rim": rim[edge],
        "dl": np.log((i_to + dvs.dark_level) / (i_from + dvs.dark_level))[edge],
        "r": r[edge],
        "ok_rel": ok_rel[edge],
        "leading": leading[edge],
        "row": raw_px[edge, 1] + 4096 * hole["truth"]["sweep_order"] + (1 << 20) * sw.cfg.seed,
        "shift_ref": np.einsum(
            "ij,ij->i", out["oracle: step + threshold + reference"] - out["oracle: step + pixel threshold"], n_hat
        )[edge],
    }
    return out


def _refit(hole: dict, shift_px: np.ndarray | None, bias: TiltBias | None = None) -> AxisTilt:
    """The hole's tilt after moving each event by ``-shift_px`` (px, (N, 2); None: as shipped), solved with ``bias``
    (its bias, u and scatter; None: not solved, the raw offset only)."""
    a, k = list(hole["args"]), dict(hole["kwargs"])
    if shift_px is not None:
        a[0] = np.asarray(a[0], dtype=np.float64) - shift_px
    k.update(sweep_bias_mm=None, u_sweep_bias_mm=0.0, offset_scatter_mm=0.0, calibrated_speeds_mm_s=None)
    if bias is not None:
        k.update(sweep_bias_mm=bias.bias_mm, u_sweep_bias_mm=bias.u_bias_mm, offset_scatter_mm=bias.scatter_mm)
    return measure_axis_tilt(*a, **k)


def _centre_fixed_radius(pts: np.ndarray, circle: np.ndarray, iters: int = 50) -> np.ndarray:
    """Huber (MAD scale) centre of a circle of fixed radius ``circle[2]`` through ``pts``, from ``circle[:2]``, px."""
    h, k, big_r = (float(x) for x in circle)
    for _ in range(iters):
        dx, dy = pts[:, 0] - h, pts[:, 1] - k
        d = np.hypot(dx, dy)
        res = d - big_r
        scale = 1.4826 * np.median(np.abs(res - np.median(res))) + 1e-9
        w = np.minimum(1.0, 1.345 * scale / np.maximum(np.abs(res), 1e-12))
        jac = -np.column_stack([dx / d, dy / d])
        step = np.linalg.solve((jac * w[:, None]).T @ jac, -(jac * w[:, None]).T @ res)
        h, k = h + step[0], k + step[1]
        if math.hypot(*step) < 1e-7:
            break
    return np.array([h, k])


def _trailing_rim(hole: dict) -> np.ndarray:
    """The raw offset (mm) with the rim's centre from its trailing half only (the pixels released on the cone, whose
    reference the panel's texture has not moved), its radius fixed at the whole rim's: an events-only variant."""
    pts, pol, _, flow, *_ = hole["args"]
    pts = np.asarray(pts, dtype=np.float64)
    circ_o, _ = _edge_circles(pts, np.asarray(pol), hole)
    d = np.hypot(pts[:, 0] - circ_o[0], pts[:, 1] - circ_o[1])
    cos_psi = ((pts - circ_o[:2]) / d[:, None]) @ (np.asarray(flow) / math.hypot(*flow))
    sel = (np.abs(d - circ_o[2]) <= float(hole["kwargs"]["edge_width_px"])) & (cos_psi < 0)
    mm_per_px = hole["kwargs"]["standoff_mm"] / hole["kwargs"]["focal_px"]
    return hole["raw"] + (circ_o[:2] - _centre_fixed_radius(pts[sel], circ_o)) * mm_per_px


def _calibrate(tilts: list[AxisTilt]) -> TiltBias:
    """The sweep bias, its u and the scatter from perpendicular holes' raw offsets (the rig's calibration)."""
    vel = [t.velocity_mm_s for t in tilts]
    u_along = [
        math.hypot(t.u_offset_mm[0] * v[0], t.u_offset_mm[1] * v[1]) / math.hypot(*v)
        for t, v in zip(tilts, vel, strict=True)
    ]
    return estimate_tilt_bias([t.offset_mm for t in tilts], u_along, vel)


def _summary(offsets: list[np.ndarray], flows: list[np.ndarray]) -> tuple[float, float, float, int]:
    along, across = [], []
    for o, f in zip(offsets, flows, strict=True):
        e = -f / np.hypot(*f)  # the camera's velocity direction (the sweep's), as tilt_bias reports it
        along.append(float(o @ e))
        across.append(float(o @ np.array([-e[1], e[0]])))
    a, c = np.array(along) * 1e3, np.array(across) * 1e3
    return float(np.sqrt(np.mean(c**2))), float(a.mean()), float(a.std(ddof=1)), a.size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="/tmp/tilt_bias_cache", help="folder of the simulated sweeps (tilt_bias's)")
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--speed", type=float, default=0.5, help="m/s")
    ap.add_argument("--no-texture", action="store_true", help="the seed-1 sweep with no texture and no scratches")
    ap.add_argument("--tilted-dev", action="store_true", help="then the tilted line on the reference's part and seeds")
    ap.add_argument("--held-out", action="store_true", help="then the held-out test part (run it once)")
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    ref = tb.panel(10, "REF")
    dvs = DvsParameters()
    cam = default_camera()
    flow_px_s = args.speed * 1e3 * cam.focal_px / 90.0
    app = Appearance()
    sigmas = {
        "optics": math.sqrt(1.0 / 12.0 + app.psf_sigma_px**2),
        "scales": edge_width_px(flow_px_s) / math.sqrt(12.0),
    }
    seeds = [1] if args.no_texture else [int(s) for s in args.seeds.split(",")]
    results: dict[str, list] = {}
    dev_tilts: dict[str, list[AxisTilt]] = {}
    flows, stats = [], []
    for seed in seeds:
        sw = _Sweep(cache, ref, [(0.0, 0.0)] * len(ref.holes), args.speed, seed, 5, texture=not args.no_texture)
        for hole in _capture(sw):
            flows.append(np.asarray(hole["args"][3], dtype=np.float64))
            results.setdefault("as shipped", []).append(hole["raw"])
            results.setdefault("events: the rim from its trailing half, the radius fixed", []).append(
                _trailing_rim(hole)
            )
            dev_tilts.setdefault("as shipped", []).append(_refit(hole, None))
            for sname, sigma in sigmas.items():
                corr = _corrections(sw, hole, dvs, sigma)
                if sname == "optics":
                    stats.append(corr["_stats"])
                for name, shift_r in corr.items():
                    if not name.startswith("_"):
                        t = _refit(hole, shift_r)
                        results.setdefault(f"{name} (sigma {sname} {sigma:.2f} px)", []).append(np.array(t.offset_mm))
                        if sname == "optics" and name in HELD_OUT_VARIANTS:
                            dev_tilts.setdefault(name, []).append(t)
    st = {k: np.concatenate([s[k] for s in stats]) for k in stats[0]}
    print(
        f"## Direct integration across each edge ({'no texture' if args.no_texture else 'textured'} panel, "
        f"{args.speed:g} m/s, seeds {seeds})\n"
    )
    print("| edge | pixel crossings | one event | sum p = +-1 | local step dL (truth): mean, sd, 5-95 % |")
    print("|---|---:|---:|---:|---:|")
    for name, m in (("rim", st["rim"]), ("inner", ~st["rim"])):
        dl = st["dl"][m]
        print(
            f"| {name} | {m.sum()} | {np.mean(st['n_ev'][m] == 1) * 100:.1f} % | "
            f"{np.mean(np.abs(st['sum_p'][m]) == 1) * 100:.1f} % | {dl.mean():+.3f}, {dl.std():.3f}, "
            f"{np.percentile(dl, 5):+.3f} .. {np.percentile(dl, 95):+.3f} |"
        )
    print(
        f"\nThe pixel's reference before the edge (truth: its level where it was last released, previous event + "
        f"{dvs.refractory_s * 1e3:g} ms refractory, against its level just outside the edge; threshold "
        f"{dvs.theta_on:g}, mismatch sd {dvs.theta_sigma:g}), and the radial shift it predicts (sigma optics):\n"
    )
    print(
        "| edge stretch | events | previous release on the panel | residual r: sd | 5-95 % | within a row: sd "
        "| its shift: sd (px) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, m in (
        ("rim, leading (panel -> cone)", st["rim"] & st["leading"]),
        ("rim, trailing (cone -> panel)", st["rim"] & ~st["leading"]),
        ("inner, leading (cone -> bore)", ~st["rim"] & st["leading"]),
        ("inner, trailing (bore -> cone)", ~st["rim"] & ~st["leading"]),
    ):
        rr = st["r"][m]
        _, row = np.unique(st["row"][m], return_inverse=True)
        row_mean = np.bincount(row, weights=rr) / np.bincount(row)
        print(
            f"| {name} | {m.sum()} | {st['ok_rel'][m].mean() * 100:.0f} % | {rr.std():.3f} | "
            f"{np.percentile(rr, 5):+.3f} .. {np.percentile(rr, 95):+.3f} | {(rr - row_mean[row]).std():.3f} "
            f"| {st['shift_ref'][m].std():.3f} |"
        )
    print()
    print("## Perpendicular holes' offset, inner centre minus rim centre (um)\n")
    print("| fit | holes | across rms | along mean | along sd |")
    print("|---|---:|---:|---:|---:|")
    for name, offs in results.items():
        rms, am, asd, n = _summary(offs, flows)
        print(f"| {name} | {n} | {rms:.1f} | {am:+.1f} | {asd:.1f} |")
    cal = {k: _calibrate(v) for k, v in dev_tilts.items()}
    if args.tilted_dev and not args.no_texture:
        tilted(cache, dvs, sigmas["optics"], args.speed, cal, 5, tuple(seeds), "Tilted dev line")
    if args.held_out and not args.no_texture:
        tilted(cache, dvs, sigmas["optics"], args.speed, cal, 6, (11, 12), "Held-out test part")


def tilted(
    cache: Path,
    dvs: DvsParameters,
    sigma_px: float,
    speed: float,
    cal: dict[str, TiltBias],
    part_seed: int,
    seeds: tuple[int, ...],
    title: str,
) -> None:
    """The tilted test line (tilts 0-3 deg in four azimuths), each variant with its bias from the reference holes:
    the held-out part (6, seeds 11-12), or the same line on the reference's part and seeds (a tilted dev set)."""
    test = tb.panel(len(tb.TEST_TILTS), "TST")
    print(f"\n## {title} (part {part_seed}, seeds {seeds}): tilt error = measured - true (deg)\n")
    for name, c in cal.items():
        print(
            f"- {name}: b = {c.bias_mm * 1e3:+.1f} +- {c.u_bias_mm * 1e3:.1f} um from {c.n_holes} reference holes, "
            f"across rms {c.across_rms_mm * 1e3:.1f} um, scatter {c.scatter_mm * 1e3:.1f} um"
        )
    table: dict = {}
    by_az: dict = {}
    for seed in seeds:
        sw = _Sweep(cache, test, list(tb.TEST_TILTS), speed, seed, part_seed)
        for hole in _capture(sw):
            true = hole["truth"].get("axis_tilt_deg", 0.0)
            az = hole["truth"].get("axis_tilt_azimuth_deg", 0.0)
            corr = _corrections(sw, hole, dvs, sigma_px)
            for name, c in cal.items():
                t = _refit(hole, corr.get(name), c)
                if math.isfinite(t.tilt_deg):
                    table.setdefault(name, {}).setdefault(true, []).append((t.tilt_deg - true, t.u_tilt_deg))
                    if true > 0:
                        by_az.setdefault(name, {}).setdefault(az, []).append(t.tilt_deg - true)
    print("\n| fit | true tilt | n | mean error | sd | max abs error | within +-2u | within 0.1 deg |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, by_tilt in table.items():
        for true, vals in sorted(by_tilt.items()):
            e, u = np.array(vals).T
            print(
                f"| {name} | {true:g} | {e.size} | {e.mean():+.3f} | {e.std(ddof=1):.3f} | {np.abs(e).max():.3f} "
                f"| {np.mean(np.abs(e) <= 2 * u) * 100:.0f} % | {np.mean(np.abs(e) <= 0.1) * 100:.0f} % |"
            )
    print()
    for name, by_tilt in table.items():
        e = np.array([x[0] for t, v in by_tilt.items() if t > 0 for x in v])
        print(
            f"- {name}: tilted holes (1-3 deg) {e.size}, rms error {np.sqrt(np.mean(e**2)):.3f} deg, "
            f"|error| <= 0.1 deg in {np.mean(np.abs(e) <= 0.1) * 100:.0f} %, max {np.abs(e).max():.3f} deg"
        )
    if by_az:
        azs = sorted(next(iter(by_az.values())))
        print("\nTilted holes (1-3 deg) by the azimuth they lean to (panel frame; 0 = along the sweep): mean error\n")
        print("| fit | " + " | ".join(f"{a:g} deg" for a in azs) + " |")
        print("|---|" + "---:|" * len(azs))
        for name, d in by_az.items():
            print(f"| {name} | " + " | ".join(f"{np.mean(d.get(a, [math.nan])):+.3f}" for a in azs) + " |")


if __name__ == "__main__":
    main()
