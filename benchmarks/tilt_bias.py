"""Axis tilt on the simulator: the sensor's offset along the sweep, its calibration, the corrected tilt's errors.

A dark bore's edge events do not sit where a bright edge's would (``countersink.perpendicularity``): the inner
circle's warped centre sits behind the rim's along the sweep. Issue 14 item 2. This script

1. sweeps a panel of perpendicular countersinks at 0.1 .. 1 m/s and prints the offset along and across the sweep
   per speed, with the two models' fits: a photoreceptor lag (``o = v dtau``, linear in the speed) and a fixed
   distance (``o = b e``, the first threshold crossing of one event per pixel per edge);
2. calibrates ``b`` with :func:`countersink.calibration.estimate_tilt_bias` on one part, one speed and one set
   of seeds (the rig's reference part);
3. inspects another part with other seeds at every speed, tilts 0, 1, 2, 3 deg in several azimuths, with that
   bias, and prints per tilt x speed the mean error, its sd, the largest ``|error|`` and the coverage of ``+-2 u``;
   a sweep outside the calibrated speeds (``CALIBRATED_SPEED_TOLERANCE``) gives no tilt and is counted apart;
4. sweeps the test part backwards too (the camera along -X, same seeds, same part and texture) and combines each
   hole's two offsets (:func:`countersink.perpendicularity.combine_opposite_sweeps`): the bias cancels without the
   calibration. The simulator has no backward sweep, so the benchmark mirrors the trajectory
   (``countersink.simulation.sweep.linear_sweep`` wrapped while it simulates).

Events are cached under ``--cache`` (one ``.npz`` per sweep), so the inspections can be rerun without simulating.
Run ``python benchmarks/tilt_bias.py`` (about 20 min on one core for the default grid).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
from pathlib import Path

import numpy as np

from countersink.calibration import estimate_tilt_bias
from countersink.camera import default_camera
from countersink.config import InspectionConfig
from countersink.perpendicularity import AxisTilt, combine_opposite_sweeps, offset_from_result_mm, tilt_for_offset_deg
from countersink.pipeline import inspect_events
from countersink.simulation import Appearance, SweepConfig, simulate_sweep
from countersink.workpiece import Hole, Workpiece

SPACING_MM = 9.0
"""Between countersinks on the panel's line: more than three outer diameters (5.2 mm), as the calibration test's."""

# workpiece A's countersink (3.3 mm bore, 0.8 mm deep at 100 deg); tilts up to the 3 deg in 4 azimuths
_T = math.tan(math.radians(50.0))
TEST_TILTS = tuple((t, az) for t in (0.0, 1.0, 2.0, 3.0) for az in (0.0, 90.0, 200.0)) + ((3.0, 315.0),)


def panel(n: int, name: str) -> Workpiece:
    """``n`` countersinks of workpiece A's size 9 mm apart on one line."""
    holes = tuple(
        Hole(f"{name}-{i + 1:02d}", 12.0 + SPACING_MM * i, 50.0, 3.3, round(3.3 + 2.0 * 0.8 * _T, 4), 100.0, 0.05)
        for i in range(n)
    )
    return Workpiece(name, holes, description="tilt study panel")


@contextlib.contextmanager
def _backward():
    """While simulating: the sweep runs along -X over the same stretch (mirrored positions, same times and pose)."""
    import countersink.simulation.sweep as sweep_module
    from countersink.simulation.trajectory import Trajectory, linear_sweep

    def mirrored(start_mm, length_mm, speed_m_s, **kw):
        tr = linear_sweep(start_mm, length_mm, speed_m_s, **kw)
        p = tr.position_mm.copy()
        p[:, 0] = 2.0 * start_mm[0] + length_mm - p[:, 0]
        return Trajectory(tr.t_us, p, tr.rotation)

    sweep_module.linear_sweep = mirrored
    try:
        yield
    finally:
        sweep_module.linear_sweep = linear_sweep


def sweep_config(wp: Workpiece, tilts, speed: float, seed: int, part_seed: int, texture: bool = True) -> SweepConfig:
    """The simulator's configuration of one sweep over the whole line (``texture=False``: no texture, no scratches)."""
    app = Appearance(texture_size_texels=512)
    if not texture:
        app = Appearance(texture_size_texels=512, texture_log_std=0.0, scratch_density_per_cm2=0.0)
    return SweepConfig(
        workpiece=wp,
        speed_m_s=speed,
        seed=seed,
        part_seed=part_seed,
        x_start_mm=0.0,
        length_mm=24.0 + SPACING_MM * len(wp.holes),
        appearance=app,
        hole_tilts=tuple((h.hole_id, t, az) for h, (t, az) in zip(wp.holes, tilts, strict=True) if t > 0),
    )


def sweep(
    cache: Path,
    wp: Workpiece,
    tilts,
    speed: float,
    seed: int,
    part_seed: int,
    backward: bool = False,
    texture: bool = True,
):
    """Simulate (or load) one sweep over the whole line: events, camera velocity, standoff, truth."""
    key = f"{wp.workpiece_id}{len(wp.holes)}_v{speed:g}_s{seed}_p{part_seed}" + ("_bwd" if backward else "")
    f = cache / (key + ("" if texture else "_notex") + ".npz")
    if not f.exists():
        cfg = sweep_config(wp, tilts, speed, seed, part_seed, texture)
        with _backward() if backward else contextlib.nullcontext():
            sw = simulate_sweep(cfg)
        md = sw.metadata.sweep
        np.savez(
            f,
            events=sw.events,
            v=np.array(md.velocity_camera_m_s),
            z=md.standoff_mm,
            truth=json.dumps(sw.ground_truth),
        )
    d = np.load(f)
    return d["events"], tuple(d["v"]), float(d["z"]), json.loads(str(d["truth"]))


def inspect(
    events, v, z, truth, bias_mm: float, u_bias_mm: float, scatter_mm: float = 0.0, speeds_m_s=None
) -> list[dict]:
    """Each countersink that crossed the principal point: its truth, measured tilt and raw offset (mm)."""
    cam = default_camera()
    cfg = InspectionConfig(
        measure_tilt=True,
        tilt_sweep_bias_mm=bias_mm,
        u_tilt_sweep_bias_mm=u_bias_mm,
        tilt_offset_scatter_mm=scatter_mm,
        tilt_calibrated_speeds_m_s=speeds_m_s,
    )
    res = inspect_events(events, cam, v, z, cfg)
    speed = math.hypot(v[0], v[1])
    gate_us = 0.3 * SPACING_MM / (speed * 1e-3)
    out = []
    for t in truth["holes"]:
        if not (t["countersunk"] and t["t_covers_principal_point_us"]):
            continue
        near = [r for r in res if r.is_countersink and abs(r.t_closest_us - t["t_center_us"]) < gate_us]
        if len(near) != 1 or not math.isfinite(near[0].axis_tilt_deg):
            outside = len(near) == 1 and "outside_calibrated_speeds" in near[0].flags
            out.append({"hole_id": t["hole_id"], "found": False, "outside": outside})
            continue
        r = near[0]
        # with bias 0 the tilt solves the raw offset (the inverse is exact)
        off, u_off = offset_from_result_mm(
            r.axis_tilt_deg, r.u_axis_tilt_deg, r.axis_tilt_azimuth_deg, r.R_mm, r.r_mm, 100.0
        )
        out.append(
            {
                "hole_id": t["hole_id"],
                "found": True,
                "true_tilt": t.get("axis_tilt_deg", 0.0),
                "true_az": t.get("axis_tilt_azimuth_deg", 0.0),
                "tilt": r.axis_tilt_deg,
                "u_tilt": r.u_axis_tilt_deg,
                "az": r.axis_tilt_azimuth_deg,
                "offset": off,
                "u_offset": u_off,
                "v_mm_s": (v[0] * 1e3, v[1] * 1e3),
                "depth_mm": r.depth_mm,
                "R_mm": r.R_mm,
                "r_mm": r.r_mm,
            }
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="/tmp/tilt_bias_cache", help="folder of the simulated sweeps")
    ap.add_argument("--skip-model", action="store_true", help="calibrate and test only (section 1 left out)")
    ap.add_argument("--speeds", default="0.1,0.25,0.5,1.0", help="m/s")
    ap.add_argument("--ref-holes", type=int, default=10)
    ap.add_argument("--cal-speeds", default="0.25,0.5,1.0", help="m/s: the reference sweeps the bias is calibrated on")
    ap.add_argument("--fb-speeds", default="0.5", help="m/s: section 4's forward + backward sweeps ('' to skip)")
    ap.add_argument("--cal-seeds", default="1,2")
    ap.add_argument("--test-seeds", default="11,12")
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    speeds = [float(s) for s in args.speeds.split(",")]
    cal_speeds = [float(s) for s in args.cal_speeds.split(",")]
    ref = panel(args.ref_holes, "REF")
    ref_tilts = [(0.0, 0.0)] * args.ref_holes
    test = panel(len(TEST_TILTS), "TST")
    cal_seeds = [int(s) for s in args.cal_seeds.split(",")]
    test_seeds = [int(s) for s in args.test_seeds.split(",")]

    # 1. the model: perpendicular holes (the reference part, every speed, calibration seeds), raw offsets
    print("## 1. Offset of perpendicular countersinks vs speed (raw, not corrected)\n")
    print("| speed (m/s) | n | along sweep (um) mean +- sd | across (um) mean +- sd | along / v (us) |")
    print("|---:|---:|---:|---:|---:|")
    rows = []
    for sp in speeds if not args.skip_model else cal_speeds:
        along, across = [], []
        for seed in cal_seeds:
            h = inspect(*sweep(cache, ref, ref_tilts, sp, seed, 5), 0.0, 0.0)
            for r in h:
                if r["found"]:
                    rows.append(r)
                    v = np.array(r["v_mm_s"])
                    e = v / np.linalg.norm(v)
                    o = np.array(r["offset"])
                    along.append(float(o @ e))
                    across.append(float(o @ np.array([-e[1], e[0]])))
        a, c = np.array(along) * 1e3, np.array(across) * 1e3
        print(
            f"| {sp:g} | {a.size} | {a.mean():+.1f} +- {a.std(ddof=1):.1f} | {c.mean():+.1f} +- {c.std(ddof=1):.1f} "
            f"| {a.mean() / (sp * 1e3) * 1e3:+.1f} |"
        )
    # the two models over all speeds: a lag (o = v dtau), a fixed distance (o = b), both (o = b + v dtau)
    vv = np.array([np.linalg.norm(r["v_mm_s"]) for r in rows])
    oa = np.array([np.array(r["offset"]) @ (np.array(r["v_mm_s"]) / np.linalg.norm(r["v_mm_s"])) for r in rows])
    dtau = float(oa @ vv / (vv @ vv))
    fast = vv >= 200.0  # mm/s: one event per pixel per edge (0.5 ms refractory, 1 px per 0.4 ms at 0.25 m/s)
    (k, b), *_ = np.linalg.lstsq(np.column_stack([vv, np.ones_like(vv)]), oa, rcond=None)
    print(
        f"\nall speeds, {vv.size} holes: lag model dtau {dtau * 1e6:+.1f} us, residual rms "
        f"{np.sqrt(np.mean((oa - vv * dtau) ** 2)) * 1e3:.1f} um; fixed distance b {oa.mean() * 1e3:+.1f} um, "
        f"residual rms {oa.std() * 1e3:.1f} um; both: b {b * 1e3:+.1f} um + v x {k * 1e6:+.1f} us, residual rms "
        f"{np.sqrt(np.mean((oa - b - k * vv) ** 2)) * 1e3:.1f} um"
    )
    if fast.any() and not fast.all():
        dt_f = float(oa[fast] @ vv[fast] / (vv[fast] @ vv[fast]))
        print(
            f"at >= 0.2 m/s ({fast.sum()} holes): lag model residual rms "
            f"{np.sqrt(np.mean((oa[fast] - vv[fast] * dt_f) ** 2)) * 1e3:.1f} um, fixed distance "
            f"{oa[fast].mean() * 1e3:+.1f} um residual rms {oa[fast].std() * 1e3:.1f} um\n"
        )

    # 2. calibration: the calibration speeds and seeds, the reference part
    cal_rows = [r for r in rows if min(abs(np.linalg.norm(r["v_mm_s"]) - c * 1e3) for c in cal_speeds) < 1.0]
    cal = estimate_tilt_bias(
        [r["offset"] for r in cal_rows], [r["u_offset"] for r in cal_rows], [r["v_mm_s"] for r in cal_rows]
    )
    print(
        f"## 2. Calibrated on {cal.n_holes} perpendicular holes at {args.cal_speeds} m/s: b = "
        f"{cal.bias_mm * 1e3:+.2f} +- {cal.u_bias_mm * 1e3:.2f} um (Birge ratio {cal.birge_ratio:.2f}; "
        f"across-sweep rms {cal.across_rms_mm * 1e3:.1f} um, rms stated u "
        f"{np.sqrt(np.mean(np.square([r['u_offset'] for r in cal_rows]))) * 1e3:.1f} um: scatter beyond it "
        f"{cal.scatter_mm * 1e3:.1f} um)\n"
    )

    # 3. test: another part and other seeds, every speed, tilted holes, corrected with the calibrated lag
    print("## 3. Corrected tilt on other seeds and parts (error = measured - true, deg)\n")
    print(
        "| true tilt (deg) | speed (m/s) | n | mean error | sd | max abs error | within +-2u | rms u "
        "| uncorrected: mean error | max abs error |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    table: dict = {}
    missed, outside = 0, {}
    for sp in speeds:
        for seed in test_seeds:
            h = inspect(
                *sweep(cache, test, TEST_TILTS, sp, seed, 6),
                cal.bias_mm,
                cal.u_bias_mm,
                cal.scatter_mm,
                cal.speeds_m_s,
            )
            for r in h:
                if not r["found"]:
                    if r.get("outside"):
                        outside[sp] = outside.get(sp, 0) + 1
                    else:
                        missed += 1
                    continue
                e = np.array(r["v_mm_s"]) / np.linalg.norm(r["v_mm_s"])
                raw = np.array(r["offset"]) + cal.bias_mm * e  # the offset before the correction
                t_raw = tilt_for_offset_deg(float(np.linalg.norm(raw)), r["R_mm"], r["r_mm"], 100.0)
                err = (r["tilt"] - r["true_tilt"], r["u_tilt"], t_raw - r["true_tilt"])
                table.setdefault((r["true_tilt"], sp), []).append(err)
    for (t, sp), vals in sorted(table.items()):
        e, u, e0 = np.array(vals).T
        print(
            f"| {t:g} | {sp:g} | {e.size} | {e.mean():+.3f} | {e.std(ddof=1) if e.size > 1 else math.nan:.3f} "
            f"| {np.abs(e).max():.3f} | {np.mean(np.abs(e) <= 2 * u) * 100:.0f} % | {np.sqrt(np.mean(u**2)):.3f} "
            f"| {e0.mean():+.3f} | {np.abs(e0).max():.3f} |"
        )
    e_all = np.array([x[0] for v in table.values() for x in v])
    print(
        f"\nall: {e_all.size} holes, |error| <= 0.1 deg in {np.mean(np.abs(e_all) <= 0.1) * 100:.0f} %, "
        f"max {np.abs(e_all).max():.3f} deg; {missed} not measured; outside the calibrated speeds "
        f"({cal.speeds_m_s[0]:g}-{cal.speeds_m_s[1]:g} m/s, no tilt): "
        + (", ".join(f"{n} at {sp:g} m/s" for sp, n in sorted(outside.items())) or "none")
    )
    if args.fb_speeds:
        forward_backward(cache, test, [float(x) for x in args.fb_speeds.split(",")], test_seeds, cal)


def _axis_tilt(r: dict) -> AxisTilt:
    """A bias-0 result back to the raw offset :func:`combine_opposite_sweeps` takes (its u along the offset for
    both components: the result keeps only that)."""
    nan = math.nan
    v = (r["v_mm_s"][0], r["v_mm_s"][1])
    return AxisTilt(nan, nan, nan, tuple(r["offset"]), u_offset_mm=(r["u_offset"], r["u_offset"]), velocity_mm_s=v)


def forward_backward(cache: Path, test: Workpiece, speeds: list[float], seeds: list[int], cal) -> None:
    """Section 4: each test hole swept both ways, the two raw offsets combined; no bias applied."""
    print("\n## 4. Forward + backward sweeps combined (no bias calibration; error = measured - true, deg)\n")
    print("| true tilt (deg) | speed (m/s) | n | mean error | sd | max abs error | within +-2u | rms u |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    table: dict = {}
    for sp in speeds:
        for seed in seeds:
            # bias 0 (the raw offsets), the calibrated scatter in u (a repeatability term, not the bias)
            fwd = inspect(*sweep(cache, test, TEST_TILTS, sp, seed, 6), 0.0, 0.0, cal.scatter_mm)
            bwd = inspect(*sweep(cache, test, TEST_TILTS, sp, seed, 6, backward=True), 0.0, 0.0, cal.scatter_mm)
            by_id = {r["hole_id"]: r for r in bwd if r["found"]}
            for f in fwd:
                b = by_id.get(f["hole_id"])
                if not (f["found"] and b):
                    continue
                both = combine_opposite_sweeps(
                    _axis_tilt(f), _axis_tilt(b), 0.5 * (f["R_mm"] + b["R_mm"]), 0.5 * (f["r_mm"] + b["r_mm"]), 100.0
                )
                if math.isfinite(both.tilt_deg):
                    table.setdefault((f["true_tilt"], sp), []).append((both.tilt_deg - f["true_tilt"], both.u_tilt_deg))
    for (t, sp), vals in sorted(table.items()):
        e, u = np.array(vals).T
        print(
            f"| {t:g} | {sp:g} | {e.size} | {e.mean():+.3f} | {e.std(ddof=1) if e.size > 1 else math.nan:.3f} "
            f"| {np.abs(e).max():.3f} | {np.mean(np.abs(e) <= 2 * u) * 100:.0f} % | {np.sqrt(np.mean(u**2)):.3f} |"
        )
    e_all = np.array([x[0] for v in table.values() for x in v])
    if e_all.size:
        print(
            f"\nall: {e_all.size} holes, |error| <= 0.1 deg in {np.mean(np.abs(e_all) <= 0.1) * 100:.0f} %, "
            f"max {np.abs(e_all).max():.3f} deg"
        )


if __name__ == "__main__":
    main()
