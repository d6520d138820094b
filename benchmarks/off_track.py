"""The sweep line beside the row of holes: what a lateral offset of the track does to the depth (docs/scales.md).

Workpiece A, its first ``--holes`` countersinks (``holes_under_test``), swept along the row at ``--speeds`` with the
sweep line moved sideways from the row's mean y by each of ``--offsets`` mm (``SweepConfig.line_y_mm``), for each
simulator seed of ``--seeds`` with part seed ``--part-seed``. Each sweep is inspected with the default configuration
and the workpiece CAD (``config_for_workpiece``); ``--no-bound`` sets ``max_track_offset_px`` beyond the field of view,
so the study sees what the fit does at every offset, not what the bound lets through; ``--no-parallax-correction``
fits each hole once with the concentric model (``correct_parallax`` off). Printed per offset and speed
(all seeds pooled): the view angle of the closest approach ``atan(offset / Z)``, targets, detected, measured
(a finite countersink depth), vouched (measured without an unreliable flag such as ``off_axis``), false detections,
duplicates, results flagged ``off_axis``, depth bias and sd of the measured targets (mm, ddof 1) and the fraction of
them within their reported ``+-U_depth_mm`` of the truth. ``--json`` also prints one JSON line per sweep.

Run ``python benchmarks/off_track.py`` (dev seeds 1 2, part seed 5; about 1 min per sweep on a loaded 2-core
machine); the held-out check: ``--seeds 11 12 --part-seed 6``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from countersink.evaluation.harness import holes_under_test, sweep_range_mm  # noqa: E402
from countersink.evaluation.scoring import score_sweep  # noqa: E402
from countersink.flags import QualityFlag  # noqa: E402
from countersink.pipeline import InspectionConfig, config_for_workpiece, inspect_events  # noqa: E402
from countersink.simulation import SweepConfig, simulate_sweep  # noqa: E402
from countersink.workpiece import load_workpiece  # noqa: E402

#: ``max_track_offset_px`` with ``--no-bound``: farther than any pixel of a sensor from its principal point.
NO_BOUND_PX = 1e6


def _off_track_targets(ground_truth: dict, ids: list[str]) -> dict:
    """The ground truth with every hole under test a target.

    The scorer's targets are the countersinks whose outer circle covers the principal point
    (``t_covers_principal_point_us``): on a line more than ``R`` (2.6 mm on A) beside the row none does, yet each
    hole under test passes through the field of view at its closest approach (``t_center_us``, inside the sweep by
    its 10 mm margin), and that is what this study asks the inspection to measure. Matching is unchanged (by panel
    position, :func:`countersink.evaluation.scoring.match_results`).
    """
    wanted = set(ids)
    holes = [
        {**h, "t_covers_principal_point_us": h["t_covers_principal_point_us"] or h["t_center_us"]}
        if h["hole_id"] in wanted
        else h
        for h in ground_truth["holes"]
    ]
    return {**ground_truth, "holes": holes}


def run_sweep(
    offset_mm: float, speed_m_s: float, seed: int, part_seed: int, n_holes: int, no_bound: bool, parallax: bool = True
) -> dict[str, object]:
    """One sweep, inspected and scored: counts and the measured targets' depth errors and ``U_depth_mm``."""
    wp = load_workpiece("A")
    ids = holes_under_test(wp, n_holes)
    x0, length = sweep_range_mm(wp, n_holes, 10.0)
    y0 = float(np.mean([h.y_mm for h in wp.holes if h.hole_id in ids]))
    cfg = SweepConfig(
        workpiece=wp,
        speed_m_s=speed_m_s,
        x_start_mm=x0,
        length_mm=length,
        line_y_mm=y0 + offset_mm,
        seed=seed,
        part_seed=part_seed,
    )
    sim = simulate_sweep(cfg)
    md = sim.metadata
    cam, vel, z = md.camera, md.sweep.velocity_camera_m_s, md.sweep.standoff_mm
    config = config_for_workpiece(InspectionConfig(), wp)
    if no_bound:
        config = replace(config, max_track_offset_px=NO_BOUND_PX)
    config = replace(config, correct_parallax=parallax)
    res = inspect_events(sim.events, cam, vel, z, config=config)
    flow_x = -cam.focal_px * float(vel[0]) * 1000.0 / z
    sc = score_sweep(res, _off_track_targets(sim.ground_truth, ids), cam, flow_x, hole_ids=ids)
    s = sc.summary()
    measured = [h for h in sc.holes if h.measured and math.isfinite(h.depth_mm)]
    return dict(
        offset_mm=offset_mm,
        speed_m_s=speed_m_s,
        seed=seed,
        part_seed=part_seed,
        standoff_mm=float(z),
        n_target=s["n_target"],
        detected=s["n_detected"],
        measured=s["n_measured"],
        false=s["n_false"],
        dup=s["n_duplicates"],
        vouched=sum(h.vouched for h in measured),
        off_axis=sum(QualityFlag.OFF_AXIS in r.flags for r in res),
        errors_mm=[h.depth_error_mm for h in measured],
        U_mm=[h.U_depth_mm for h in measured],
    )


def _row(runs: list[dict[str, object]]) -> str:
    r0 = runs[0]
    errs = np.array([e for r in runs for e in r["errors_mm"]], dtype=np.float64)
    big_u = np.array([u for r in runs for u in r["U_mm"]], dtype=np.float64)
    tot = {
        k: sum(int(r[k]) for r in runs)
        for k in ("n_target", "detected", "measured", "vouched", "false", "dup", "off_axis")
    }
    angle = math.degrees(math.atan(float(r0["offset_mm"]) / float(r0["standoff_mm"])))
    bias = f"{errs.mean():+.4f}" if errs.size else "-"
    sd = f"{errs.std(ddof=1):.4f}" if errs.size > 1 else "-"
    inside = f"{np.mean(np.abs(errs) <= big_u):.2f}" if errs.size else "-"
    return (
        f"| {r0['speed_m_s']:g} | {r0['offset_mm']:g} | {angle:.1f} | {tot['n_target']} | {tot['detected']} | "
        f"{tot['measured']} | {tot['vouched']} | {tot['false']} | {tot['dup']} | {tot['off_axis']} | "
        f"{bias} | {sd} | {inside} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.0, 2.0, 3.0, 4.0, 6.0, 9.0, 12.0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.5, 1.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--part-seed", type=int, default=5)
    ap.add_argument("--holes", type=int, default=8, help="countersinks of workpiece A under test")
    ap.add_argument("--no-bound", action="store_true", help="max_track_offset_px beyond the field of view")
    ap.add_argument("--no-parallax-correction", action="store_true", help="one concentric fit (correct_parallax off)")
    ap.add_argument("--jobs", type=int, default=1, help="sweeps run in parallel processes")
    ap.add_argument("--json", action="store_true", help="also print one JSON line per sweep")
    args = ap.parse_args(argv)
    cases = [(o, v, s) for v in args.speeds for o in args.offsets for s in args.seeds]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [
            pool.submit(run_sweep, o, v, s, args.part_seed, args.holes, args.no_bound, not args.no_parallax_correction)
            for o, v, s in cases
        ]
        runs = []
        for f in futures:
            runs.append(f.result())
            if args.json:
                print(json.dumps(runs[-1]), flush=True)
    print(
        f"\nseeds {args.seeds}, part seed {args.part_seed}, {args.holes} countersinks of A"
        + (", no lateral bound" if args.no_bound else "")
        + (", no parallax correction" if args.no_parallax_correction else "")
    )
    print(
        "| m/s | offset mm | angle deg | targets | det | meas | vouched | false | dup | off_axis | "
        "bias mm | sd mm | in U |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for v in args.speeds:
        for o in args.offsets:
            print(_row([r for r in runs if r["speed_m_s"] == v and r["offset_mm"] == o]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
