"""The panel's radiance from an intensity frame (countersink.radiance) and the lag term's bandwidth it sets."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest

from countersink.radiance import (
    HoleRadiance,
    IntensityFrame,
    frame_lag_cutoffs,
    lag_cutoff_hz,
    read_hole_radiance,
)
from countersink.uncertainty import DEFAULT_PHOTORECEPTOR_CUTOFF_HZ, LAG_FACTOR, sensor_lag_std_px

FS = 1023


class FrameHole(NamedTuple):
    center_px: tuple[float, float]
    t_ref_us: float
    r_px: float
    R_px: float


PANEL, WALL, BORE = 0.27, 0.43, 0.037  # cell 30's levels (anodised aluminium under coaxial light)


def _synthetic(cx: float, cy: float, r: float, big_r: float, shape=(120, 200), sigma: float = 0.002, seed: int = 0):
    """A frame of one countersink: panel, wall and bore at known levels, read noise sigma, 10-bit quantisation."""
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    rho = np.hypot(xx - cx, yy - cy)
    img = np.where(rho < r, BORE, np.where(rho < big_r, WALL, PANEL))
    img = img + np.random.default_rng(seed).normal(0.0, sigma, shape)
    return IntensityFrame(np.clip(np.rint(img * FS), 0, FS).astype(np.int32), FS, 1_000_000, sigma * FS)


def test_the_reading_recovers_the_known_levels_and_the_centre_within_the_noise():
    frame = _synthetic(101.3, 60.6, 14.0, 24.0)
    # predicted 3 px behind along the flow (the events' latency times the image speed): refined on the bore
    got = read_hole_radiance(frame.relative_intensity(), (98.3, 60.6), 14.0, 24.0, (-10_000.0, 0.0))
    assert got is not None
    assert math.hypot(got.center_px[0] - 101.3, got.center_px[1] - 60.6) < 0.3, got.center_px
    tol = 0.002 + 1.0 / FS  # one pixel's read noise plus one DN: a median of hundreds of pixels lies well inside
    for name, want in (("panel", PANEL), ("wall", WALL), ("bore", BORE)):
        assert abs(getattr(got, name) - want) < tol, (name, getattr(got, name))
    for name in ("panel_leading", "panel_trailing"):
        assert abs(getattr(got, name) - PANEL) < tol
    assert abs(got.inner_dark - WALL) < tol and abs(got.outer_dark - PANEL) < tol


def test_a_ring_reaching_the_frame_s_border_is_not_read():
    frame = _synthetic(20.0, 60.0, 14.0, 24.0)
    assert read_hole_radiance(frame.relative_intensity(), (20.0, 60.0), 14.0, 24.0, (1.0, 0.0)) is None


def test_the_bandwidth_is_the_lit_panel_s_at_full_intensity_and_the_two_rings_in_quadrature():
    lit = HoleRadiance((0.0, 0.0), 1.2, 1.1, 0.05, 1.2, 1.0, 1.1, 1.0)
    assert lag_cutoff_hz(lit, 3000.0, 1 / FS) == 3000.0  # both sides at or above full scale: the default term
    dark = HoleRadiance((0.0, 0.0), PANEL, WALL, BORE, PANEL, PANEL, WALL, WALL)
    f = lag_cutoff_hz(dark, 3000.0, 1 / FS)
    w = 10_000.0
    tau_i, tau_o = (1.0 / (2 * math.pi * 3000.0 * i) for i in (WALL, PANEL))
    per_ring = math.pi * w / (8 * math.sqrt(3))  # u of one radius per unit of its time constant
    assert sensor_lag_std_px(w, f) == pytest.approx(per_ring * math.hypot(tau_i, tau_o), rel=1e-12)
    # 3.1 times the lit panel's term at these levels (cell 30's)
    assert sensor_lag_std_px(w, f) / sensor_lag_std_px(w, 3000.0) == pytest.approx(3.09, abs=0.01)
    assert LAG_FACTOR == pytest.approx(per_ring * math.sqrt(2) / w)  # equal rings: the lit-panel factor
    black = HoleRadiance((0.0, 0.0), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert lag_cutoff_hz(black, 3000.0, 1 / FS) == pytest.approx(3000.0 / FS)  # the floor: slow, never "no lag"


def test_holes_outside_the_frame_take_the_slowest_bandwidth_read_and_none_read_gives_none():
    frame = _synthetic(101.3, 60.6, 14.0, 24.0)
    flow = (-10_000.0, 0.0)
    seen = FrameHole((101.3, 60.6), frame.t_us, 14.0, 24.0)
    gone = FrameHole((101.3, 60.6), frame.t_us - 50_000, 14.0, 24.0)  # 500 px on: out of the frame
    cut, rd = frame_lag_cutoffs(frame, [seen, gone], flow, DEFAULT_PHOTORECEPTOR_CUTOFF_HZ)
    assert rd[0] is not None and rd[1] is None
    assert cut[0] is not None and cut[1] == cut[0] and cut[0] < 0.5 * DEFAULT_PHOTORECEPTOR_CUTOFF_HZ
    cut, rd = frame_lag_cutoffs(frame, [gone], flow, DEFAULT_PHOTORECEPTOR_CUTOFF_HZ)
    assert cut == [None] and rd == [None]


def test_bad_input_names_what_is_wrong():
    with pytest.raises(ValueError, match="full_scale_dn"):
        IntensityFrame(np.zeros((4, 4), np.int32), 0, 0)
    with pytest.raises(ValueError, match=r"lie in \[0, full_scale_dn"):
        IntensityFrame(np.full((4, 4), 2000, np.int32), FS, 0)
    with pytest.raises(ValueError, match="integer array"):
        IntensityFrame(np.zeros((4, 4)), FS, 0)
    img = np.zeros((50, 50))
    with pytest.raises(ValueError, match="0 < r < R"):
        read_hole_radiance(img, (25.0, 25.0), 10.0, 5.0, (1.0, 0.0))
    with pytest.raises(ValueError, match="flow_px_s"):
        read_hole_radiance(img, (25.0, 25.0), 5.0, 10.0, (0.0, 0.0))
    lit = HoleRadiance((0.0, 0.0), 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="floor"):
        lag_cutoff_hz(lit, 3000.0, 0.0)
    with pytest.raises(ValueError, match="full_scale_cutoff_hz"):
        lag_cutoff_hz(lit, -1.0, 1 / FS)


def test_the_simulated_aps_frame_reads_the_rendered_panel_within_its_noise():
    """A short sweep of workpiece A (lit bare aluminium): the noisy 10-bit frame's reading of its hole agrees with
    the same frame rendered without noise to within one pixel's noise, and is stamped in the events' clock."""
    from countersink.simulation import SweepConfig, simulate_sweep
    from countersink.simulation.aps import ApsParameters, aps_frame
    from countersink.simulation.scene import Appearance
    from countersink.workpiece import load_workpiece

    wp = load_workpiece("A")
    kw = dict(workpiece=wp, speed_m_s=0.5, length_mm=4.0, appearance=Appearance(texture_size_texels=256))
    sim = simulate_sweep(SweepConfig(seed=1, epoch_us=1_000_000, x_start_mm=wp.holes[0].x_mm - 2.0, **kw))
    t_mid = 0.5 * (float(sim.trajectory.t_us[0]) + float(sim.trajectory.t_us[-1]))
    noisy = aps_frame(sim, t_mid, np.random.default_rng(3))
    clean = aps_frame(sim, t_mid, np.random.default_rng(3), ApsParameters(read_noise_rel=0.0, full_well_e=0.0))
    assert noisy.t_us == round(t_mid) + 1_000_000 and noisy.full_scale_dn == 1023
    assert noisy.dn.shape == (sim.metadata.camera.height_px, sim.metadata.camera.width_px)
    h = next(h for h in sim.ground_truth["holes"] if h["hole_id"] == wp.holes[0].hole_id)
    vx = -sim.metadata.camera.focal_px * 0.5 * 1000.0 / 90.0 * np.sign(sim.metadata.sweep.velocity_camera_m_s[0])
    c = np.asarray(h["center_px"], float) + np.array([vx, 0.0]) * (t_mid - (h["t_center_us"] - 1_000_000)) * 1e-6
    args = (tuple(c), h["inner_radius_px"], h["outer_radius_px"], (vx, 0.0))
    a = read_hole_radiance(noisy.relative_intensity(), *args)
    b = read_hole_radiance(clean.relative_intensity(), *args)
    assert a is not None and b is not None
    p = ApsParameters()
    for name in ("panel", "wall", "bore", "wall_leading", "wall_trailing"):
        level = getattr(b, name)
        sigma = math.sqrt(level / p.full_well_e + p.read_noise_rel**2) + 1.0 / p.full_scale_dn
        assert abs(getattr(a, name) - level) < sigma, (name, getattr(a, name), level)
    assert 0.3 < b.panel < 1.0 and b.bore < 0.1 < b.wall < b.panel  # a lit panel, a darker wall, a black bore


@pytest.mark.slow
def test_dark_dev_cell_14_is_covered_with_the_measured_radiance_and_a_lit_frame_changes_nothing():
    """Stress dev cell 14 (0.94 m/s, ring light on primer), trial 0: with the lit panel's bandwidth both vouched
    depths lie more than U below the truth (-0.066 and -0.077 mm against U 0.048 mm); the same sweep inspected with
    its intensity frame (the panel at 0.66, the cone wall at 0.41 of full scale: the wall bounds both edges,
    about 1.2 kHz) has both inside +-U, with the depths unchanged. A frame that reads full scale everywhere (a
    lit panel) gives results identical to no frame: the lit-panel term is the frame term at I = 1."""
    from dataclasses import replace

    from countersink.evaluation import stress
    from countersink.evaluation.scoring import score_sweep

    cell = stress.draw_cell(14)
    wp = stress.cell_workpiece(cell)
    sim, _ = stress.simulate_cell(cell, 0)
    rig = stress.rig_knowledge(cell, sim, wp)
    cfg = stress.inspection_config(rig)
    ids = [h.hole_id for h in wp.countersinks]

    def inspected(r):
        res, _ = stress.inspect_timed(sim.events, r, cfg)
        sc = score_sweep(res, sim.ground_truth, r.camera, r.flow_x_px_s, hole_ids=ids)
        return res, [(h.depth_error_mm, h.U_depth_mm) for h in sc.holes if h.measured and h.vouched]

    default, lit_panel = inspected(rig)
    frame = stress.sweep_frame(sim, cell.seed + 1)
    framed, measured = inspected(replace(rig, panel_frame=frame))
    assert len(lit_panel) == 2 and len(measured) == 2, (lit_panel, measured)
    assert all(e < -u for e, u in lit_panel), lit_panel
    assert all(abs(e) <= u for e, u in measured), measured
    assert [e for e, _ in measured] == [e for e, _ in lit_panel]
    full = replace(frame, dn=np.full_like(frame.dn, frame.full_scale_dn))
    same, _ = inspected(replace(rig, panel_frame=full))
    assert [repr(r) for r in same] == [repr(r) for r in default]  # field by field (NaN fields too)
    assert [r.U_depth_mm for r in framed] != [r.U_depth_mm for r in default]
