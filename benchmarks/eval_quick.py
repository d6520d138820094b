"""Quick accuracy evaluation of the inspection pipeline on simulated sweeps.

For workpieces A, B, C at 0.1, 0.5 and 1.0 m/s, simulates a 150 mm sweep (seed 1, texture 512),
runs :func:`countersink.pipeline.inspect_events` with the Huber and the OLS circle fit and prints a
Markdown table: detection rate of the countersinks that cross the principal point, false detections
(results not matching any true hole, or a second result for the same hole), misclassifications,
and depth bias / sigma (mm) of the perspective-corrected and of the paper's formula.

Ground truth is used only to score. Usage: ``python benchmarks/eval_quick.py [--length-mm 150]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from countersink.pipeline import InspectionConfig, inspect_events
from countersink.simulation import Appearance, SweepConfig, simulate_sweep
from countersink.workpiece import load_workpiece


def match_results(results, ground_truth, camera, flow_x_px_s, tol_us=None):
    """Match results to true holes by the time they cross the principal point.

    Returns ``(pairs, unmatched_results)`` with ``pairs`` a list of ``(result, hole)``; a hole is
    matched at most once (the nearest result), other results for it are unmatched.
    """
    holes = [h for h in ground_truth["holes"] if h["t_in_view_us"] is not None]
    for h in holes:
        h["_t_cross_us"] = h["t_center_us"] + (camera.cx_px - h["center_px"][0]) / flow_x_px_s * 1e6
    if tol_us is None:
        # a quarter of the smallest hole spacing, in time
        xs = sorted(h["_t_cross_us"] for h in holes)
        tol_us = 0.25 * (min(np.diff(xs)) if len(xs) > 1 else 1e6)
    cand = []
    for i, r in enumerate(results):
        for j, h in enumerate(holes):
            dt = abs(r.t_closest_us - h["_t_cross_us"])
            if dt <= tol_us:
                cand.append((dt, i, j))
    cand.sort()
    used_r, used_h, pairs = set(), set(), []
    for _, i, j in cand:
        if i in used_r or j in used_h:
            continue
        used_r.add(i)
        used_h.add(j)
        pairs.append((results[i], holes[j]))
    unmatched = [r for i, r in enumerate(results) if i not in used_r]
    return pairs, unmatched


def score(results, gt, camera, flow_x):
    pairs, unmatched = match_results(results, gt, camera, flow_x)
    target = [h for h in gt["holes"] if h["countersunk"] and h["t_covers_principal_point_us"] is not None]
    found = {h["hole_id"] for _, h in pairs}
    n_det = sum(h["hole_id"] in found for h in target)
    cls_err = sum(r.is_countersink != h["countersunk"] for r, h in pairs if h["t_covers_principal_point_us"])
    errs = [
        (r.depth_mm - h["depth_mm"], r.depth_paper_mm - h["depth_mm"])
        for r, h in pairs
        if h["countersunk"] and r.is_countersink and h["t_covers_principal_point_us"] is not None
    ]
    e = np.array(errs).reshape(-1, 2)
    return dict(n_target=len(target), n_det=n_det, n_false=len(unmatched), cls_err=cls_err, err=e)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--length-mm", type=float, default=150.0)
    ap.add_argument("--workpieces", default="ABC")
    ap.add_argument("--speeds", default="0.1,0.5,1.0")
    args = ap.parse_args()
    rows = []
    for wp in args.workpieces:
        for speed in (float(s) for s in args.speeds.split(",")):
            t0 = time.time()
            sim = simulate_sweep(
                SweepConfig(
                    workpiece=load_workpiece(wp), speed_m_s=speed, x_start_mm=0.0, length_mm=args.length_mm,
                    appearance=Appearance(texture_size_texels=512), seed=1,
                )  # fmt: skip
            )
            t_sim = time.time() - t0
            md = sim.metadata
            cam = md.camera
            v = md.sweep.velocity_camera_m_s
            flow_x = -cam.focal_px * v[0] * 1000.0 / md.sweep.standoff_mm
            for loss in ("huber", "ols"):
                t1 = time.time()
                res = inspect_events(sim.events, cam, v, md.sweep.standoff_mm, InspectionConfig(loss=loss))
                t_run = time.time() - t1
                s = score(res, sim.ground_truth, cam, flow_x)
                e = s["err"]
                fmt = lambda a: f"{a:+.3f}" if np.isfinite(a) else "n/a"  # noqa: E731
                bias = e.mean(axis=0) if e.size else np.array([np.nan, np.nan])
                sd = e.std(axis=0, ddof=1) if e.shape[0] > 1 else np.array([np.nan, np.nan])
                mx = np.abs(e).max(axis=0) if e.size else np.array([np.nan, np.nan])
                rows.append(
                    f"| {wp} | {speed:.1f} | {loss} | {s['n_det']}/{s['n_target']} | {s['n_false']} | {s['cls_err']} "
                    f"| {fmt(bias[0])} | {sd[0]:.3f} | {mx[0]:.3f} | {fmt(bias[1])} | {sd[1]:.3f} | {mx[1]:.3f} "
                    f"| {len(sim.events) / 1e6:.2f} | {t_sim:.0f} / {t_run:.1f} |"
                )
                print(rows[-1], flush=True)
    print()
    print(
        "| wp | speed m/s | loss | detected csk | false det. | misclass. | bias persp. mm | sigma persp. mm "
        "| max abs persp. mm | bias paper mm | sigma paper mm | max abs paper mm | Mev | sim s / pipeline s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(r)


if __name__ == "__main__":
    main()
