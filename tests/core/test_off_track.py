"""A sweep line beside the row of holes: the merge window runs along the track, the lateral offset has its own bound.

The merge window (``max_fit_distance_px``, :data:`countersink.scales.VIEW_ANGLE_TOLERANCE_DEG`) is measured from a
hole's closest approach along its track; the closest approach's distance from the principal point (the track's
lateral offset) is bounded by ``max_track_offset_px`` (:data:`countersink.scales.TRACK_OFFSET_VIEW_ANGLE_DEG`, the
off-track study in docs/scales.md). Before, both were one disc about the principal point, and a line 3 mm beside
the row flagged every hole ``off_axis``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from countersink.camera import default_camera
from countersink.config import InspectionConfig
from countersink.depth import estimate_depth
from countersink.detector import HoleCandidate, HoleDetector
from countersink.flags import QualityFlag
from countersink.measure import measure_candidate, track_offsets_px
from countersink.scales import (
    PARALLAX_TOLERANCE_EDGE_SIGMAS,
    TRACK_OFFSET_VIEW_ANGLE_DEG,
    VIEW_ANGLE_TOLERANCE_DEG,
    HoleSizes,
    pixel_scales,
)

F8 = 8.0 / 0.009  # 8 mm lens, 9 um pixels: 888.9 px
Z_MM = 90.0
FLOW = (-5000.0, 0.0)  # px/s: about 0.5 m/s at the development rig


def _candidate(lateral_px: float, along_px: float = 0.0, flow=FLOW) -> HoleCandidate:
    """A countersink (bore 12 px, rim 26 px) whose track passes ``lateral_px`` beside the principal point, fitted
    ``along_px`` along the track from its closest approach.

    As a real countersink images: the bore's edge at ``Z + Z'`` is displaced toward the principal point by the
    parallax ``(c - p) Z' / (Z + Z')``, and only half of it shows (ON events, the half on the lateral side: its
    offset then moves a concentric fit's bore radius at first order); the rim is whole (either polarity)."""
    cam = default_camera()
    speed = math.hypot(*flow)
    ux, uy = flow[0] / speed, flow[1] / speed
    cx = cam.cx_px - uy * lateral_px + ux * along_px
    cy = cam.cy_px + ux * lateral_px + uy * along_px
    zp = estimate_depth(12.0, 26.0, focal_px=cam.focal_px, standoff_mm=Z_MM, angle_deg=100.0, perspective=True)
    s_in = Z_MM / (Z_MM + zp.depth_mm)
    cx_in, cy_in = cam.cx_px + (cx - cam.cx_px) * s_in, cam.cy_px + (cy - cam.cy_px) * s_in
    rng = np.random.default_rng(3)
    a = rng.uniform(0.0, np.pi, 2500)  # the bore's half ring, ON
    d = 12.0 + rng.normal(0.0, 0.3, a.size)
    bore = np.c_[cx_in + d * np.cos(a), cy_in + d * np.sin(a)]
    a = rng.uniform(0.0, 2.0 * np.pi, 3000)  # the rim, whole
    d = 26.0 + rng.normal(0.0, 0.3, a.size)
    rim = np.c_[cx + d * np.cos(a), cy + d * np.sin(a)]
    pol = np.r_[np.ones(2500), np.where(np.cos(a) < 0, 1, -1)].astype(np.int8)
    t_ref = 100_000
    t_closest = t_ref - along_px / speed * 1e6
    return HoleCandidate(
        1,
        np.vstack([bore, rim]),
        pol,
        (cx + 0.5, cy - 0.5),
        t_ref,
        t_closest,
        9,
        5,
        (t_ref - 2000, t_ref + 2000),
        math.hypot(cx - cam.cx_px, cy - cam.cy_px),
        "left_fov",
        flow_px_s=flow,
    )


def test_track_offsets_split_the_distance_into_along_and_lateral():
    along, lateral = track_offsets_px(_candidate(60.0, along_px=25.0))
    assert along == pytest.approx(25.0, abs=1e-3) and lateral == pytest.approx(60.0, abs=1e-3)
    # a diagonal flow: the same split, whatever the direction of the sweep
    along, lateral = track_offsets_px(_candidate(40.0, along_px=-10.0, flow=(3000.0, -4000.0)))
    assert along == pytest.approx(10.0, abs=1e-3) and lateral == pytest.approx(40.0, abs=1e-3)
    # a sender without the flow: the whole distance is along the track (the former disc)
    cand = replace(_candidate(60.0), flow_px_s=None)
    assert track_offsets_px(cand) == (pytest.approx(60.0, abs=1e-3), 0.0)
    # a camera at rest (zero flow: the robot stopped with the hole in view) has no track either: the former disc,
    # so such a hole 60 px from the principal point stays off_axis rather than passing for an off-track one
    cand = replace(_candidate(60.0), flow_px_s=(0.0, 0.0))
    assert track_offsets_px(cand) == (pytest.approx(60.0, abs=1e-3), 0.0)


def test_a_hole_passing_beside_the_principal_point_is_measured_and_one_beyond_the_bound_is_off_axis():
    cam = default_camera()
    c = InspectionConfig().resolved(cam.focal_px, Z_MM, math.hypot(*FLOW))
    assert c.max_track_offset_px > 3.0 * c.max_fit_distance_px  # two directions, two bounds
    on = measure_candidate(_candidate(0.0), cam, Z_MM, c)
    beside = measure_candidate(_candidate(3.0 * c.max_fit_distance_px), cam, Z_MM, c)
    assert on.is_countersink and beside.is_countersink
    assert QualityFlag.OFF_AXIS not in on.flags and QualityFlag.OFF_AXIS not in beside.flags
    # the parallax taken out: the same depth as on the axis (one correction from a first fit: 0.1 % of it is left)
    assert beside.depth_mm == pytest.approx(on.depth_mm, abs=2e-3)
    # past the lateral bound: off_axis, as the former disc flagged every hole 3 mm (1.5 windows) off the row
    assert QualityFlag.OFF_AXIS in measure_candidate(_candidate(1.05 * c.max_track_offset_px), cam, Z_MM, c).flags
    old_disc = replace(c, max_track_offset_px=c.max_fit_distance_px)
    assert QualityFlag.OFF_AXIS in measure_candidate(_candidate(1.5 * c.max_fit_distance_px), cam, Z_MM, old_disc).flags


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_parallax_between_the_edges_is_taken_out_off_the_track(side):
    """60 px beside the axis the bore's edge of a 1.2 mm deep countersink is 0.77 px off the rim's centre: one
    concentric fit of its half-seen bore reads the depth 0.036 mm off (the sign follows the side of the track);
    with the bore's points moved by the parallax from a first fit, within 0.002 mm of the same hole on the axis."""
    cam = default_camera()
    c = InspectionConfig().resolved(cam.focal_px, Z_MM, math.hypot(*FLOW))
    on = measure_candidate(_candidate(0.0), cam, Z_MM, c).depth_mm
    beside = _candidate(side * 60.0)
    assert measure_candidate(beside, cam, Z_MM, c).depth_mm == pytest.approx(on, abs=2e-3)
    uncorrected = measure_candidate(beside, cam, Z_MM, replace(c, correct_parallax=False)).depth_mm
    assert side * (on - uncorrected) > 0.02
    # on the axis (within the merge window) the hole is fitted once: the result does not depend on the switch
    assert measure_candidate(_candidate(0.0), cam, Z_MM, replace(c, correct_parallax=False)).depth_mm == on


def test_a_track_cut_by_the_sweeps_end_is_still_off_axis():
    """Fitted where it was last seen, farther along the track than the merge window from its closest approach, on
    a track through the principal point: ``off_axis``, as before (its events come from the end of a cut track)."""
    cam = default_camera()
    c = InspectionConfig().resolved(cam.focal_px, Z_MM, math.hypot(*FLOW))
    cut = measure_candidate(_candidate(0.0, along_px=1.5 * c.max_fit_distance_px), cam, Z_MM, c)
    assert QualityFlag.OFF_AXIS in cut.flags
    inside = measure_candidate(_candidate(0.0, along_px=0.5 * c.max_fit_distance_px), cam, Z_MM, c)
    assert QualityFlag.OFF_AXIS not in inside.flags


def test_the_lateral_bound_is_the_view_angle_and_the_parallax_only_without_its_correction():
    s = pixel_scales(F8, Z_MM, HoleSizes(2.6, 1.25, 6.35, 0.1))  # shallow countersinks: the view angle binds
    assert s.max_track_offset_px == pytest.approx(F8 * math.tan(math.radians(TRACK_OFFSET_VIEW_ANGLE_DEG)))
    assert s.max_fit_distance_px == pytest.approx(F8 * math.tan(math.radians(VIEW_ANGLE_TOLERANCE_DEG)))
    # without the parallax correction a 20 mm deep feature's edges part by more than an edge sigma first
    deep_sizes = HoleSizes(2.6, 1.25, 6.35, 20.0)
    deep = pixel_scales(F8, Z_MM, deep_sizes, parallax_corrected=False)
    parallax = PARALLAX_TOLERANCE_EDGE_SIGMAS * deep.edge_sigma_px * (Z_MM + 20.0) / 20.0
    assert deep.max_track_offset_px == pytest.approx(parallax) and parallax < s.max_track_offset_px
    # with it, the view angle alone (the correction makes the two edges concentric whatever their depth)
    assert pixel_scales(F8, Z_MM, deep_sizes).max_track_offset_px == pytest.approx(s.max_track_offset_px)
    off = InspectionConfig(hole_sizes=deep_sizes, correct_parallax=False).resolved(F8, Z_MM)
    assert off.max_track_offset_px == pytest.approx(parallax)
    # the bound follows the lens: the same view angle through a 16 mm lens is twice the pixels
    twice = pixel_scales(2.0 * F8, Z_MM, HoleSizes(2.6, 1.25, 6.35, 0.1))
    assert twice.max_track_offset_px == pytest.approx(2.0 * s.max_track_offset_px)


@pytest.mark.slow
def test_a_sweep_line_6_mm_beside_the_row_measures_its_countersinks():
    """Workpiece A at 0.5 m/s, 60 mm (G01-L, -P, -R), the line 6 mm beside the row: both countersinks measured
    within their stated U and without ``off_axis``; the former disc about the principal point flags every hole."""
    from countersink.config import config_for_workpiece
    from countersink.simulation import Appearance, SweepConfig, simulate_sweep
    from countersink.workpiece import load_workpiece

    wp = load_workpiece("A")
    y_row = next(h.y_mm for h in wp.holes if h.hole_id == "A-G01-L")
    cfg = SweepConfig(
        workpiece=wp,
        speed_m_s=0.5,
        x_start_mm=0.0,
        length_mm=60.0,
        line_y_mm=y_row + 6.0,
        seed=1,
        part_seed=5,
        appearance=Appearance(texture_size_texels=512),
    )
    sim = simulate_sweep(cfg)
    md = sim.metadata
    det = HoleDetector(
        md.camera, md.sweep.velocity_camera_m_s, md.sweep.standoff_mm, config_for_workpiece(InspectionConfig(), wp)
    )
    cands = det.feed(sim.events) + det.finish()
    z, c = md.sweep.standoff_mm, det.config
    results = [measure_candidate(k, md.camera, z, c) for k in cands]
    truth = {h["hole_id"]: h for h in sim.ground_truth["holes"]}
    flow = np.array([-md.camera.focal_px * md.sweep.velocity_camera_m_s[0] * 1000.0 / z, 0.0])
    n_measured = 0
    for hid in ("A-G01-L", "A-G01-R"):
        h = truth[hid]
        near = [
            r
            for r in results
            if np.hypot(
                *(np.array(r.center_px) - np.array(h["center_px"]) - flow * (r.t_ref_us - h["t_center_us"]) / 1e6)
            )
            < 5.0
        ]
        assert len(near) == 1, hid
        r = near[0]
        assert r.is_countersink and QualityFlag.OFF_AXIS not in r.flags, (hid, r.flags)
        assert abs(r.depth_mm - h["depth_mm"]) <= r.U_depth_mm, (hid, r.depth_mm, h["depth_mm"], r.U_depth_mm)
        n_measured += 1
    assert n_measured == 2
    old_disc = replace(c, max_track_offset_px=c.max_fit_distance_px)
    assert all(QualityFlag.OFF_AXIS in measure_candidate(k, md.camera, z, old_disc).flags for k in cands)
