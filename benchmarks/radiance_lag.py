"""Coverage of U on the stress grid with the sensor-lag term at the panel's measured radiance, before / after.

Each sweep of a cell is simulated once and inspected twice, exactly as the grid inspects it (``stress.inspect_timed``):
without a frame (the lit panel's 3 kHz, "before") and with the sweep's intensity frame (``stress.sweep_frame``: a
DAVIS-style APS frame at the sweep's middle, 10 bit, read and shot noise; ``RigKnowledge.panel_frame``, "after").
Prints per cell the coverage inside +-U of the vouched measured countersinks, the mean U, the bias, and the frame's
reading (medians over the cell's read holes of the panel, wall and bore intensity relative to full scale, and the
lag-term bandwidth). Dev cells by default; ``--holdout`` runs held-out cells (report only: never tune on it).

    python benchmarks/radiance_lag.py --cells 4 11 14 30 --trials 1
    python benchmarks/radiance_lag.py --holdout --cells 13 17 --trials 1
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from countersink.evaluation import stress
from countersink.evaluation.coverage import coverage_rows, is_gross
from countersink.evaluation.scoring import score_sweep
from countersink.radiance import frame_lag_cutoffs


def run(cells: list[int], trials: int, log=print) -> tuple[list[dict], list[dict]]:
    """Per-hole rows (``U_before_mm``, ``U_after_mm``) and per-sweep frame readings of the cells."""
    per_hole, readings = [], []
    for ci in cells:
        cell = stress.draw_cell(ci)
        wp = stress.cell_workpiece(cell)
        ids = [h.hole_id for h in wp.countersinks]
        t0 = time.perf_counter()
        for k in range(trials):
            sim, _ = stress.simulate_cell(cell, k)
            rig = stress.rig_knowledge(cell, sim, wp)
            cfg = stress.inspection_config(rig)
            before, _ = stress.inspect_timed(sim.events, rig, cfg)
            framed = replace(rig, panel_frame=stress.sweep_frame(sim, cell.seed + 1 + k))
            after, _ = stress.inspect_timed(sim.events, framed, cfg)
            sb = score_sweep(before, sim.ground_truth, rig.camera, rig.flow_x_px_s, hole_ids=ids)
            sa = score_sweep(after, sim.ground_truth, rig.camera, rig.flow_x_px_s, hole_ids=ids)
            for hb, ha in zip(sb.holes, sa.holes, strict=True):
                assert hb.hole_id == ha.hole_id and hb.depth_mm == ha.depth_mm or not hb.measured
                per_hole.append(
                    {
                        "cell": ci,
                        "trial": k,
                        "hole_id": hb.hole_id,
                        "measured": int(hb.measured),
                        "vouched": int(hb.vouched),
                        "depth_error_mm": hb.depth_error_mm,
                        "U_before_mm": hb.U_depth_mm,
                        "U_after_mm": ha.U_depth_mm,
                        "gross": int(bool(hb.measured) and is_gross(hb.r_error_mm, hb.R_error_mm, cell.px_per_mm)),
                    }
                )
            cs = [r for r in before if r.is_countersink and r.R_px > r.r_px > 0]
            cut, rd = frame_lag_cutoffs(framed.panel_frame, cs, rig.flow_px_s, rig.photoreceptor_cutoff_hz)
            for r, f in zip(rd, cut, strict=True):
                if r is not None:
                    readings.append(
                        {
                            "cell": ci,
                            "trial": k,
                            "panel": r.panel,
                            "wall": r.wall,
                            "bore": r.bore,
                            "inner_dark": r.inner_dark,
                            "outer_dark": r.outer_dark,
                            "cutoff_hz": f,
                        }
                    )
        log(f"{cell.short()}: {time.perf_counter() - t0:.1f} s")
    return per_hole, readings


def table(per_hole: list[dict], readings: list[dict]) -> str:
    head = "| cell | speed m/s | measured | gross | inside +-U before | after | after, without gross"
    head += " | mean U before / after mm | bias mm | panel | wall | bore | bandwidth Hz |"
    lines = [head, "|" + "---|" * 13]
    cells = list(dict.fromkeys(r["cell"] for r in per_hole))
    for sel_cells, name in [*(([c], str(c)) for c in cells), (cells, "pooled")]:
        rows = [r for r in per_hole if r["cell"] in sel_cells]
        b = coverage_rows([{**r, "U_depth_mm": r["U_before_mm"]} for r in rows], ())
        a = coverage_rows([{**r, "U_depth_mm": r["U_after_mm"]} for r in rows], ())
        ag = coverage_rows([{**r, "U_depth_mm": r["U_after_mm"]} for r in rows if not r["gross"]], ())
        rd = [r for r in readings if r["cell"] in sel_cells]
        keys = ("panel", "wall", "bore", "cutoff_hz")
        med = {k: float(np.median([r[k] for r in rd])) if rd else float("nan") for k in keys}
        n_gross = sum(r["gross"] for r in rows if r["measured"] and r["vouched"])

        def frac(x: list[dict]) -> str:
            return f"{x[0]['n_covered']}/{x[0]['n']}" if x and x[0]["n"] else "-"

        speed = f"{stress.draw_cell(sel_cells[0]).speed_m_s:.2f}" if len(sel_cells) == 1 else ""
        mu = f"{b[0]['mean_U_mm']:.4f} / {a[0]['mean_U_mm']:.4f}" if b and b[0]["n"] else "-"
        bias = f"{b[0]['bias_mm']:+.4f}" if b and b[0]["n"] else "-"
        n = b[0]["n"] if b else 0
        lines.append(
            f"| {name} | {speed} | {n} | {n_gross} | {frac(b)} | {frac(a)} | {frac(ag)} | {mu} | {bias} | "
            f"{med['panel']:.3f} | {med['wall']:.3f} | {med['bore']:.3f} | {med['cutoff_hz']:.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", nargs="+", type=int, help="cells of the half (default: every dev cell that measures)")
    ap.add_argument("--trials", type=int, default=stress.REDUCED_TRIALS)
    ap.add_argument("--holdout", action="store_true", help="held-out cells (report only)")
    ap.add_argument("--out", default="results/radiance_lag")
    args = ap.parse_args()
    split = "holdout" if args.holdout else "dev"
    allowed = set(stress.select_cells(split))
    cells = args.cells or [4, 5, 6, 8, 11, 14, 18, 20, 26, 28, 30]
    bad = [c for c in cells if c not in allowed]
    if bad:
        raise SystemExit(f"cells {bad} are not {split} cells (--holdout selects the held-out half)")
    t0 = time.perf_counter()
    per_hole, readings = run(cells, args.trials, log=lambda s: print(s, flush=True))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{split}_per_hole.json").write_text(json.dumps({"per_hole": per_hole, "readings": readings}, indent=1))
    print(f"\n## stress grid, {split} cells: sensor lag at the lit panel (before) / at the measured radiance (after)\n")
    print(table(per_hole, readings))
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
