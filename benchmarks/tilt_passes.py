"""Several passes over one panel: do the axis tilt's offset errors average out between passes?

The tilt's limit is the scatter of each hole's inner-against-outer centre offset (15-25 um per component on a
textured panel, where 0.1 deg needs about 7 um; docs/standoff.md). If that scatter came from the sensor (pixel
thresholds, noise, each pixel's state when the edge arrives) a rig could average it down with ``N`` passes, by
``sqrt N`` where the passes' errors are independent. This script sweeps one panel of ten perpendicular
countersinks (``tilt_bias.panel``, workpiece A's size, 9 mm apart) at 0.5 m/s several times, each pass's sweep
line a fraction of a millimetre beside the last (0, +-0.25, +-0.5, +0.75 mm: 2.5-7.5 px at 90 mm, so other
pixels see each hole, all well inside the fit window), same panel, texture and light. With no bias correction
(``tilt_sweep_bias_mm = 0``) the offset across the sweep has no bias and is all error; along the sweep each pass's
mean (the sensor's bias) is removed. It prints per component the rms per pass, the correlation of the holes'
errors between passes, and the rms of the mean of the first ``n`` passes beside what independent errors would give.

Events are not cached; each pass's offsets are (``--cache``, one JSON per pass). About 6 min on one core.
Run ``python benchmarks/tilt_passes.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import tilt_bias as tb  # noqa: E402

from countersink.simulation import simulate_sweep  # noqa: E402

PASS_OFFSETS_MM = (0.0, 0.25, -0.25, 0.5, -0.5, 0.75)
"""Each pass's sweep line beside the row, mm (the panel's line is at y = 50 mm)."""


def pass_offsets(off_mm: float, speed_m_s: float, seed: int, part_seed: int) -> dict[str, list[float]]:
    """One pass: each perpendicular countersink's raw offset (inner centre minus outer, panel mm, x along the sweep)."""
    wp = tb.panel(10, "MP")
    cfg = replace(
        tb.sweep_config(wp, [(0.0, 0.0)] * len(wp.holes), speed_m_s, seed, part_seed), line_y_mm=50.0 + off_mm
    )
    sw = simulate_sweep(cfg)
    md = sw.metadata.sweep
    rows = tb.inspect(sw.events, md.velocity_camera_m_s, md.standoff_mm, sw.ground_truth, 0.0, 0.0)
    return {r["hole_id"]: [float(r["offset"][0]), float(r["offset"][1])] for r in rows if r["found"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="/tmp/tilt_passes_cache", help="folder of each pass's offsets (JSON)")
    ap.add_argument("--speed", type=float, default=0.5, help="sweep speed, m/s")
    ap.add_argument("--seed", type=int, default=1, help="simulator seed (sensor, texture) shared by every pass")
    ap.add_argument("--part-seed", type=int, default=5, help="the as-made part")
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    passes = {}
    for off in PASS_OFFSETS_MM:
        f = cache / f"v{args.speed:g}_s{args.seed}_p{args.part_seed}_off{off:+.2f}.json"
        if not f.exists():
            f.write_text(json.dumps(pass_offsets(off, args.speed, args.seed, args.part_seed)))
        passes[off] = json.loads(f.read_text())
    ids = sorted(set.intersection(*(set(p) for p in passes.values())))
    a = np.array([[passes[o][h] for h in ids] for o in PASS_OFFSETS_MM]) * 1000.0  # passes x holes x (along, across)
    print(f"{len(ids)} perpendicular countersinks in all {len(PASS_OFFSETS_MM)} passes, {args.speed:g} m/s\n")
    print("| component | rms per pass (um) | correlation between passes: mean (range) |")
    print("|---|---|---|")
    comps = {}
    for k, name in ((1, "across (no bias)"), (0, "along (each pass's mean removed)")):
        x = a[:, :, k] - (a[:, :, k].mean(axis=1, keepdims=True) if k == 0 else 0.0)
        comps[name] = x
        c = np.corrcoef(x)[np.triu_indices(len(x), 1)]
        per = " / ".join(f"{v:.1f}" for v in np.sqrt((x**2).mean(axis=1)))
        print(f"| {name} | {per} | {c.mean():+.2f} ({c.min():+.2f} .. {c.max():+.2f}) |")
    print("\n| passes averaged | across: rms (um) | independent would be | along: rms (um) | independent would be |")
    print("|---:|---:|---:|---:|---:|")
    for n in range(1, len(PASS_OFFSETS_MM) + 1):
        cells = []
        for x in comps.values():
            cells += [f"{np.sqrt((x[:n].mean(axis=0) ** 2).mean()):.1f}", f"{np.sqrt((x[:n] ** 2).mean() / n):.1f}"]
        print(f"| {n} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
