"""Several rows of holes in one field of view: what a batch of a fixed number of events does to detection.

The off-track change (docs/scales.md, "Off the track") measures a countersink whose track passes up to
``F tan 9.4 deg`` (14.9 mm at 90 mm) beside the principal point, so one sweep could measure two or three rows of
holes. This script sweeps three rows 12 mm apart (4 countersinks of workpiece A's size each, 9 mm apart along the
row, the rows staggered by 3 mm) along the middle row at 0.5 m/s and inspects the same events with batches of
``N_e`` events (the paper's 10 000, the default, and larger). It prints, per ``N_e``, the results, the countersinks
measured with no flag, and each result's depth error against the simulator's truth (matched by crossing time,
within a quarter of the along-row spacing).

What it shows (the lead's run, seed 1, part seed 5): with ``N_e`` = 10 000 a batch lasts 0.65 ms (15 M events/s with
twelve holes in view), a hole's cluster holds fewer than ``min_cluster_events`` (300) of it, and nothing is detected
between about 10 and 100 ms: every result is ``off_axis`` (fitted at a track's end). With 25 000 (1.6 ms, the
duration of a default batch in the main job's 6 M events/s: 8 px of image motion at 0.5 m/s) and with 30 000, all
12 are tracked through their closest approach and measured. Both constants are event counts, set for one hole in
view: batching by image motion instead is the change this points to (not made).

Run ``python benchmarks/rows_in_view.py [--batch-events 10000 25000 30000]`` (about 2 min: one simulated sweep).
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from countersink.camera import default_camera
from countersink.pipeline import InspectionConfig, config_for_workpiece, inspect_events
from countersink.simulation import Appearance, SweepConfig, simulate_sweep
from countersink.workpiece import Hole, Workpiece

ROWS_Y_MM = (38.0, 50.0, 62.0)
"""The rows' y on the panel, mm: 12 mm apart, the outer two 12 mm (7.6 deg at 90 mm) beside the sweep line."""
PITCH_MM = 9.0
"""Along a row, mm (more than three outer diameters, as the tilt study's panel)."""


def three_rows() -> Workpiece:
    """Three rows of four countersinks of workpiece A's size (3.3 mm bore, 0.8 mm deep, 100 deg)."""
    big = round(3.3 + 2.0 * 0.8 * math.tan(math.radians(50.0)), 4)
    holes = tuple(
        Hole(f"R{row}-{i + 1}", 12.0 + PITCH_MM * i + 3.0 * row, y, 3.3, big, 100.0, 0.05)
        for row, y in enumerate(ROWS_Y_MM)
        for i in range(4)
    )
    return Workpiece("ROWS3", holes, description="three rows 12 mm apart in one field of view")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--batch-events", type=int, nargs="+", default=[10_000, 25_000, 30_000], help="N_e values to compare"
    )
    ap.add_argument("--speed", type=float, default=0.5, help="sweep speed, m/s")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--part-seed", type=int, default=5)
    args = ap.parse_args()
    wp = three_rows()
    cfg = SweepConfig(
        workpiece=wp,
        speed_m_s=args.speed,
        seed=args.seed,
        part_seed=args.part_seed,
        x_start_mm=0.0,
        length_mm=70.0,
        line_y_mm=ROWS_Y_MM[1],
        appearance=Appearance(texture_size_texels=512),
    )
    sw = simulate_sweep(cfg)
    md = sw.metadata.sweep
    cam = default_camera()
    truth = [h for h in sw.ground_truth["holes"] if h["countersunk"]]
    gate_us = 0.25 * PITCH_MM / 3.0 / (args.speed * 1e-3)  # rows staggered by 3 mm: crossings 3 mm apart
    span_ms = (int(sw.events["t"][-1]) - int(sw.events["t"][0])) / 1e3
    print(f"{len(sw.events) / 1e6:.2f} M events over {span_ms:.0f} ms; {len(truth)} countersinks in 3 rows\n")
    print("| N_e | batch (ms) | results | countersinks, no flag | flags seen | depth error of the unflagged (mm) |")
    print("|---:|---:|---:|---:|---|---|")
    for ne in args.batch_events:
        ic = dataclasses.replace(config_for_workpiece(InspectionConfig(), wp), batch_events=ne)
        res = inspect_events(sw.events, cam, md.velocity_camera_m_s, md.standoff_mm, ic)
        good = [r for r in res if r.is_countersink and not r.flags]
        errs = []
        for r in good:
            near = [t for t in truth if abs(t["t_center_us"] - r.t_closest_us) < gate_us]
            if len(near) == 1:
                errs.append(r.depth_mm - near[0]["depth_mm"])
        flags = ", ".join(sorted({str(f) for r in res for f in r.flags})) or "-"
        e = np.array(errs)
        stat = f"n {e.size}, mean {e.mean():+.4f}, sd {e.std(ddof=1):.4f}" if e.size > 1 else "-"
        print(f"| {ne} | {ne / len(sw.events) * span_ms:.2f} | {len(res)} | {len(good)} | {flags} | {stat} |")


if __name__ == "__main__":
    main()
