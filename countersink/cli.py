"""Command line: ``countersink simulate | convert | run``.

``simulate`` writes a recording (any supported format) and its ground truth for a workpiece and speed;
``convert`` streams between formats; ``run`` is the main job (a full simulated sweep, summarised).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workpiece", default="A", help="A, B, C or a workpiece YAML/JSON file (default: A)")
    p.add_argument("--speed-m-s", type=float, default=0.5, help="sweep speed, m/s (default: 0.5)")
    p.add_argument("--standoff-mm", type=float, default=90.0, help="camera height above the panel (default: 90)")
    p.add_argument("--camera", help="camera file (YAML/JSON); default: DVXplorer with an 8 mm lens")
    p.add_argument("--preset", default="default", help="DVS parameter preset: default, noisy, ideal")
    p.add_argument("--length-mm", type=float, help="sweep length (default: the whole panel)")
    p.add_argument("--x-start-mm", type=float, help="sweep start along the panel (default: 0)")
    p.add_argument("--speed-ripple", type=float, default=0.0, help="relative speed ripple, e.g. 0.02")
    p.add_argument("--lateral-drift-mm", type=float, default=0.0, help="robot tracking drift amplitude, mm")
    p.add_argument("--nominal", action="store_true", help="true dimensions exactly nominal (no scatter)")
    p.add_argument("--full-frame", action="store_true", help="render all rows, not only the hole band")
    p.add_argument("--seed", type=int, default=0)


def _sweep_config(args: argparse.Namespace):
    from countersink.camera import load_camera
    from countersink.simulation import SweepConfig, preset
    from countersink.workpiece import load_workpiece

    kw = {}
    if args.camera:
        kw["camera"] = load_camera(args.camera)
    if args.nominal:
        kw["scatter"] = None
    return SweepConfig(
        workpiece=load_workpiece(args.workpiece),
        speed_m_s=args.speed_m_s,
        standoff_mm=args.standoff_mm,
        dvs=preset(args.preset),
        length_mm=args.length_mm,
        x_start_mm=args.x_start_mm,
        speed_ripple=args.speed_ripple,
        lateral_drift_mm=args.lateral_drift_mm,
        full_frame=args.full_frame,
        seed=args.seed,
        **kw,
    )


def run_simulate(args: argparse.Namespace) -> int:
    from countersink.io import FORMATS, open_writer
    from countersink.simulation import simulate_sweep

    cfg = _sweep_config(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = simulate_sweep(cfg, progress=not args.quiet)
    wall = time.perf_counter() - t0
    stem = f"{cfg.workpiece.workpiece_id}_{cfg.speed_m_s:g}ms_seed{cfg.seed}"
    written = []
    for fmt in args.format:
        path = out / f"{stem}{FORMATS[fmt].extensions[0]}"
        with open_writer(path, res.metadata, format=fmt) as w:
            for k in range(0, len(res.events), 1_000_000):
                w.write(res.events[k : k + 1_000_000])
        written.append(str(path))
    gt_path = out / f"{stem}.truth.json"
    gt_path.write_text(json.dumps(res.ground_truth, indent=1))
    print(json.dumps({
        "events": int(len(res.events)),
        "sensor_time_s": res.trajectory.duration_us * 1e-6,
        "wall_time_s": round(wall, 2),
        "recordings": written,
        "ground_truth": str(gt_path),
    }, indent=1))
    return 0


def run_main_job(args: argparse.Namespace) -> int:
    """The main job: a full simulated sweep, inspected, scored against the simulator's ground truth.

    The inspection sees only the events, the camera file and the commanded sweep (velocity, standoff);
    the ground truth is read afterwards, to score. (The services issue moves this onto Zenoh.)
    """
    import numpy as np

    from countersink.pipeline import InspectionConfig, inspect_events
    from countersink.simulation import simulate_sweep

    cfg = _sweep_config(args)
    t0 = time.perf_counter()
    res = simulate_sweep(cfg, progress=not args.quiet)
    t_sim = time.perf_counter() - t0
    ev = res.events
    sensor_s = res.trajectory.duration_us * 1e-6
    meta = res.metadata
    t0 = time.perf_counter()
    results = inspect_events(ev, meta.camera, meta.sweep.velocity_camera_m_s, meta.sweep.standoff_mm,
                             InspectionConfig())
    t_inspect = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ground_truth.json").write_text(json.dumps(res.ground_truth, indent=1))
    (out / "holes.json").write_text(json.dumps([r.to_dict() for r in results], indent=1, default=float))
    np.save(out / "events.npy", ev)

    print(f"workpiece {cfg.workpiece.workpiece_id}: {len(cfg.workpiece.holes)} holes "
          f"({len(cfg.workpiece.countersinks)} countersunk), sweep {cfg.speed_m_s:g} m/s over "
          f"{res.trajectory.position_mm[-1, 0] - res.trajectory.position_mm[0, 0]:.0f} mm")
    print(f"simulated {len(ev):,} events in {sensor_s:.2f} s of sensor time ({len(ev) / sensor_s / 1e6:.2f} Mev/s) "
          f"in {t_sim:.1f} s; inspected in {t_inspect:.1f} s")
    truth = res.ground_truth["holes"]
    # score only: match each result to the true hole nearest in time of closest approach; results the
    # inspection flagged off-axis choose last, so a spurious off-axis cluster cannot take a real hole's match
    used: set[int] = set()
    match: dict[int, dict] = {}
    for r in sorted(results, key=lambda r: ("off_axis" in r.flags, r.hole_number)):
        cands = [(abs(h["t_center_us"] - r.t_closest_us), i) for i, h in enumerate(truth) if i not in used]
        dt, i = min(cands) if cands else (None, None)
        if dt is not None and dt < 20_000:
            used.add(i)
            match[r.hole_number] = truth[i]
    errors = []
    print(f"{'#':>3} {'hole':<10} {'csk':>3} {'depth mm':>8} {'true mm':>8} {'error mm':>8} {'R px':>6} "
          f"{'r px':>6} flags")
    for r in results:
        h = match.get(r.hole_number)
        err = r.depth_mm - h["depth_mm"] if (h and h["countersunk"] and r.is_countersink) else None
        if err is not None:
            errors.append(err)
        print(f"{r.hole_number:>3} {h['hole_id'] if h else '(none)':<10} {'yes' if r.is_countersink else 'no':>3} "
              f"{r.depth_mm:>8.4f} {h['depth_mm'] if h else float('nan'):>8.4f} "
              f"{err if err is not None else float('nan'):>+8.4f} {r.R_px:>6.2f} {r.r_px:>6.2f} {','.join(r.flags)}")
    centred = [i for i, h in enumerate(truth) if h["countersunk"] and h["t_covers_principal_point_us"]]
    found = sum(1 for i in centred if i in used)
    false = len(results) - len(used)
    e = np.array(errors) if errors else np.full(2, np.nan)
    print(f"countersinks passing the optical axis detected {found}/{len(centred)}, false detections {false}; "
          f"depth error vs truth: bias {e.mean():+.4f} mm, sigma {e.std(ddof=1):.4f} mm (paper: 0.025 mm sigma)")
    print(f"wrote {out / 'holes.json'}, {out / 'ground_truth.json'}, {out / 'events.npy'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from countersink.io import FORMATS, RecordingError
    from countersink.io.convert import add_convert_subparser

    writable = sorted(name for name, info in FORMATS.items() if info.can_write)
    parser = argparse.ArgumentParser(prog="countersink", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p_sim = sub.add_parser("simulate", help="simulate a sweep: recording(s) + ground truth")
    _add_sweep_arguments(p_sim)
    p_sim.add_argument("--format", nargs="+", default=["hdf5"], choices=writable,
                       help="recording format(s) to write (default: hdf5)")
    p_sim.add_argument("--out", default="results/simulate", help="output folder")
    p_sim.add_argument("--quiet", action="store_true", help="no progress bar")
    p_sim.set_defaults(func=run_simulate)

    p_run = sub.add_parser("run", help="main job: a full simulated sweep, inspected and scored")
    _add_sweep_arguments(p_run)
    p_run.add_argument("--out", default="results/run", help="output folder")
    p_run.add_argument("--quiet", action="store_true", help="no progress bar")
    p_run.set_defaults(func=run_main_job)

    add_convert_subparser(sub)

    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError, RecordingError) as exc:  # a message naming the problem, not a traceback
        print(f"countersink {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
