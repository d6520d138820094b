"""The randomized stress grid: cells drawn over the simulator's physical axes, half of them held out.

Cells
-----
Cell ``i`` is one seeded random draw (``numpy.random.default_rng([MASTER_SEED, i])``) of every axis of
:mod:`countersink.simulation.axes`: sensor and lens, standoff, hole layout (a line of countersinks or a
nut-plate group), hole diameter, countersink angle and depth, pilot diameter, ligament, sweep speed,
lighting and reflectance presets, the cone's specular exponent (glints), an outer-edge gap (half the
cells), DVS thresholds / mismatch / refractory period / shot noise / leak / jitter, and a wall-clock
epoch offset (half the cells). A draw is kept only if the rig could inspect it at all
(:func:`cell_feasibility`); otherwise the same generator draws again, so a cell is a pure function of
its index. Each cell is ``trials`` sweeps of the same as-made part (``part_seed`` = the cell's seed,
sensor seeds ``seed + 1 + k``), a few holes, holes entering and leaving the sensor on both sides
(a sweep over a longer panel), the renderer's row band around the hole line.

Split
-----
Half of the cells are held out: chosen once by :func:`draw_split` with :data:`SPLIT_SEED` and written to
``countersink/data/evaluation/stress_split.json`` (seed and rule in the file). The held-out cells are
not looked at while developing the inspection; the report gives both halves separately.

Inspection
----------
Rig-blind, as a new user's: it knows the camera file, the standoff, the commanded sweep velocity and
the expected hole-size range in mm (:class:`RigKnowledge`), never the truth; the configuration comes
from :func:`inspection_config` alone. Detection (:class:`~countersink.pipeline.HoleDetector`) and the fit
(:func:`~countersink.pipeline.measure_candidate`) run as in :func:`~countersink.pipeline.inspect_events`,
with the fit of every candidate timed.

Per cell (pooled over its trials)
---------------------------------
Counts of :func:`countersink.evaluation.scoring.score_sweep` (targets, detected, measured, duplicates,
false, misclassified), plus *split*: target holes reported by two or more results, a result belonging to
the hole whose true outer circle (projected at the result's reference time with the commanded flow)
holds the result's centre. Depth errors (reported - as made): bias, RMSE, max; ``sigma_d``: the mean
over the target holes of the standard deviation (ddof=1) of the hole's depth over the trials (the
paper's precision); fit time per hole (mean and max over every fitted candidate, ms).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from countersink.camera import CameraIntrinsics
from countersink.evaluation.harness import _f, _git_commit, _versions, _write_csv
from countersink.evaluation.scoring import score_sweep
from countersink.measure import rig_budget_inputs
from countersink.pipeline import HoleDetector, HoleResult, InspectionConfig, measure_candidate
from countersink.radiance import IntensityFrame, frame_lag_cutoffs
from countersink.scales import STATIC_EDGE_WIDTH_PX, HoleSizes
from countersink.simulation import axes
from countersink.simulation.aps import aps_frame
from countersink.simulation.dvs import DvsParameters
from countersink.simulation.sweep import SweepConfig, simulate_sweep
from countersink.uncertainty import DEFAULT_PHOTORECEPTOR_CUTOFF_HZ
from countersink.workpiece import Hole, Workpiece, nut_plate_line

MASTER_SEED = 20261215
SPLIT_SEED = 1215
N_CELLS = 32
TRIALS = 3
REDUCED_TRIALS = 2
REDUCED_N_CELLS = 3
SPLIT_FILE = Path(__file__).resolve().parents[1] / "data" / "evaluation" / "stress_split.json"
SPLIT_RULE = (
    "holdout = sorted(numpy.random.default_rng(split_seed).choice(n_cells, n_cells // 2, replace=False)); "
    "dev = the other cells"
)

#: holes per cell: countersinks of a ``line`` layout; a ``nut_plate`` cell is one group (2 countersinks, 1 pilot)
LINE_COUNTERSINKS = 3
#: the largest countersink may span this fraction of the sensor's short side (room for the ring's edge,
#: the tracker's view of the whole circle and the row band's margin)
MAX_HOLE_FRACTION_OF_SHORT_SIDE = 0.8
#: the two edges must be resolvable: R - r spans at least the static width of a warped edge
#: (:data:`countersink.scales.STATIC_EDGE_WIDTH_PX`, 3 px); below it the rings overlap and no method measures depth
MIN_EDGE_SEPARATION_PX = STATIC_EDGE_WIDTH_PX
#: compute bound of one sweep (not physics): at most 6e8 rendered pixel-samples (weighted by the number of
#: lights, see :func:`estimated_pixel_samples`), ~30 s at the ~20 M/s the renderer reaches with the default
#: two lights on this project's 2-core machine (benchmarks/bench_simulator.py)
MAX_PIXEL_SAMPLES = 6e8
#: the issue's accuracy targets apply up to this speed (2 m/s is reported)
TARGET_SPEED_LIMIT_M_S = 1.0
#: the random stream of a sweep's intensity frame's noise, beside its sensor seed (:func:`sweep_frame`)
APS_FRAME_STREAM = 1


@dataclass(frozen=True)
class StressCell:
    """One drawn cell: every axis value (units in the names).

    ``seed`` seeds the as-made part (``part_seed``) and, plus ``1 + k``, trial k's sensor; ``attempt``
    counts the infeasible draws rejected before this one.
    """

    index: int
    seed: int
    attempt: int
    sensor: str
    lens_mm: float
    standoff_mm: float
    layout: str
    hole_diameter_mm: float
    angle_deg: float
    depth_mm: float
    pilot_diameter_mm: float
    ligament_mm: float
    speed_m_s: float
    lighting: str
    reflectance: str
    cone_shininess: float
    outer_gap_arc_deg: float
    outer_gap_contrast: float
    theta: float
    theta_sigma: float
    refractory_s: float
    shot_noise_rate_hz: float
    leak_rate_hz: float
    jitter_s: float
    epoch_us: int

    @property
    def camera(self) -> CameraIntrinsics:
        return axes.camera_for(self.sensor, self.lens_mm)

    @property
    def px_per_mm(self) -> float:
        """Image scale on the panel, ``F / Z``, px/mm."""
        return self.camera.focal_px / self.standoff_mm

    @property
    def outer_radius_mm(self) -> float:
        """Nominal countersink radius at the surface, ``r + Z' tan(phi/2)``, mm."""
        return 0.5 * self.hole_diameter_mm + self.depth_mm * math.tan(math.radians(self.angle_deg) / 2)

    def short(self) -> str:
        """One line naming the cell's axes."""
        gap = "no gap"
        if self.outer_gap_arc_deg:
            gap = f"gap {self.outer_gap_arc_deg:.0f}deg@{self.outer_gap_contrast:.2f}"
        return (
            f"cell {self.index}: {self.sensor} {self.lens_mm:g} mm at {self.standoff_mm:.0f} mm "
            f"({self.px_per_mm:.1f} px/mm), {self.speed_m_s:.2f} m/s, {self.layout} "
            f"d {self.hole_diameter_mm:.2f} {self.angle_deg:g}deg depth {self.depth_mm:.2f}, "
            f"{self.lighting}/{self.reflectance}, {gap}"
        )


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _draw_once(index: int, rng: np.random.Generator, attempt: int) -> StressCell:
    sensor = str(rng.choice(list(axes.SENSORS)))
    reflectance = str(rng.choice(list(axes.REFLECTANCE)))
    gap = bool(rng.random() < 0.5)
    return StressCell(
        index=index,
        seed=int(rng.integers(0, 2**31 - 1)),
        attempt=attempt,
        sensor=sensor,
        lens_mm=float(rng.choice(axes.LENSES_MM)),
        standoff_mm=float(rng.uniform(*axes.STANDOFF_MM)),
        layout=str(rng.choice(axes.LAYOUTS)),
        hole_diameter_mm=float(rng.uniform(*axes.HOLE_DIAMETER_MM)),
        angle_deg=float(rng.choice(axes.ANGLES_DEG)),
        depth_mm=float(rng.uniform(*axes.DEPTH_MM)),
        pilot_diameter_mm=float(rng.uniform(*axes.HOLE_DIAMETER_MM)),
        ligament_mm=float(rng.uniform(*axes.LIGAMENT_MM)),
        speed_m_s=_loguniform(rng, *axes.SPEED_M_S),
        lighting=str(rng.choice(axes.LIGHTINGS)),
        reflectance=reflectance,
        cone_shininess=_loguniform(rng, *axes.REFLECTANCE[reflectance]["shininess"]),
        outer_gap_arc_deg=float(rng.uniform(*axes.GAP_ARC_DEG)) if gap else 0.0,
        outer_gap_contrast=_loguniform(rng, *axes.GAP_CONTRAST) if gap else 1.0,
        theta=float(rng.uniform(*axes.THETA)),
        theta_sigma=float(rng.uniform(*axes.THETA_SIGMA)),
        refractory_s=_loguniform(rng, *axes.REFRACTORY_S),
        shot_noise_rate_hz=_loguniform(rng, *axes.SHOT_NOISE_HZ),
        leak_rate_hz=_loguniform(rng, *axes.LEAK_HZ),
        jitter_s=float(rng.uniform(*axes.JITTER_S)),
        epoch_us=int(rng.integers(*axes.EPOCH_US)) if rng.random() < 0.5 else 0,
    )


def draw_cell(index: int, master_seed: int = MASTER_SEED) -> StressCell:
    """Cell ``index`` of the grid: the first feasible draw of ``default_rng([master_seed, index])``.

    Parameters
    ----------
    index : int
        0-based cell index.
    master_seed : int
        Seed of the whole grid.
    """
    if index < 0:
        raise ValueError(f"cell index must be >= 0, got {index}")
    rng = np.random.default_rng([master_seed, index])
    for attempt in range(10_000):
        cell = _draw_once(index, rng, attempt)
        if cell_feasibility(cell) is None:
            return cell
    raise RuntimeError(f"no feasible draw for cell {index} in 10000 attempts")  # pragma: no cover


def cell_workpiece(cell: StressCell) -> Workpiece:
    """The cell's part: ``LINE_COUNTERSINKS`` countersinks in a line, or one nut-plate group.

    Neighbouring holes are ``ligament_mm`` apart edge to edge (countersink outer edges; the pilot's
    through hole). Holes lie on y = 50 mm; the panel is long enough for the sweep's run-in and run-out.
    """
    big_r = cell.outer_radius_mm
    outer_d = round(2.0 * big_r, 4)
    wid = f"S{cell.index:02d}"
    if cell.layout == "nut_plate":
        offset = big_r + 0.5 * cell.pilot_diameter_mm + cell.ligament_mm
        return nut_plate_line(
            wid,
            pilot_mm=round(cell.pilot_diameter_mm, 4),
            rivet_mm=round(cell.hole_diameter_mm, 4),
            depth_mm=cell.depth_mm,
            rivet_offset_mm=offset,
            n_groups=1,
            length_mm=1000.0,
            angle_deg=cell.angle_deg,
        )
    pitch = 2.0 * big_r + cell.ligament_mm
    x0 = 500.0 - pitch * (LINE_COUNTERSINKS - 1) / 2
    holes = tuple(
        Hole(f"{wid}-C{k + 1}", x0 + k * pitch, 50.0, round(cell.hole_diameter_mm, 4), outer_d, cell.angle_deg)
        for k in range(LINE_COUNTERSINKS)
    )
    return Workpiece(wid, holes, length_mm=1000.0, description=f"stress cell {cell.index}: {cell.short()}")


def sweep_extent_mm(cell: StressCell, workpiece: Workpiece) -> tuple[float, float]:
    """``(x_start_mm, length_mm)``: every hole enters the sensor at one side and leaves it at the other.

    The run-in and run-out are half the sensor's width on the panel plus the largest outer radius and
    1 mm, so no hole is in view at the first or the last instant (as in a sweep over a longer panel).
    """
    cam = cell.camera
    xs = [h.x_mm for h in workpiece.holes]
    margin = 0.5 * cam.width_px / cell.px_per_mm + cell.outer_radius_mm + 1.0
    return min(xs) - margin, max(xs) - min(xs) + 2.0 * margin


def estimated_pixel_samples(cell: StressCell) -> float:
    """Pixel-samples the renderer evaluates for one sweep of the cell (its cost, before simulating).

    Rows: the band around the hole line (largest hole, 6 px margin each side); samples: image motion of
    at most 0.5 px, or 1 ms, between render samples (:func:`countersink.simulation.sweep._sample_times_s`).
    Weighted by ``(n_lights + 3) / 5``: every pixel-sample shades the panel once per light, about as
    costly as the rest of a sample for three lights (so the default pair weighs 1, the 12-light dome 3).
    """
    cam = cell.camera
    m = cell.px_per_mm
    rows = min(2.0 * cell.outer_radius_mm * m + 13.0, cam.height_px)
    _, length = sweep_extent_mm(cell, cell_workpiece(cell))
    samples = max(length * m / 0.5, length / (cell.speed_m_s * 1000.0) / 1e-3)
    n_lights = len(axes.light_offsets_mm(cell.lighting, cell.standoff_mm))
    return rows * cam.width_px * samples * (n_lights + 3) / 5.0


def cell_feasibility(cell: StressCell) -> str | None:
    """Why a drawn rig could not inspect (or the grid could not afford) the cell; None when it can.

    - countersink diameter above ``MAX_OUTER_TO_HOLE_RATIO`` times the hole (no such fastener);
    - the largest hole wider than ``MAX_HOLE_FRACTION_OF_SHORT_SIDE`` of the sensor's short side;
    - ``R - r`` below ``MIN_EDGE_SEPARATION_PX`` in the image (edges not resolvable);
    - more than ``MAX_PIXEL_SAMPLES`` to render per sweep (compute bound).
    """
    big_r, r = cell.outer_radius_mm, 0.5 * cell.hole_diameter_mm
    if 2.0 * big_r > axes.MAX_OUTER_TO_HOLE_RATIO * cell.hole_diameter_mm:
        return f"countersink diameter {2 * big_r:.2f} mm > {axes.MAX_OUTER_TO_HOLE_RATIO} x hole"
    cam = cell.camera
    m = cell.px_per_mm
    largest = max(2.0 * big_r, cell.pilot_diameter_mm if cell.layout == "nut_plate" else 0.0)
    if largest * m > MAX_HOLE_FRACTION_OF_SHORT_SIDE * min(cam.width_px, cam.height_px):
        return f"largest hole {largest * m:.0f} px does not fit the sensor"
    if (big_r - r) * m < MIN_EDGE_SEPARATION_PX:
        return f"R - r = {(big_r - r) * m:.1f} px < {MIN_EDGE_SEPARATION_PX} px"
    cost = estimated_pixel_samples(cell)
    if cost > MAX_PIXEL_SAMPLES:
        return f"{cost:.2g} pixel-samples per sweep > {MAX_PIXEL_SAMPLES:.2g}"
    return None


def draw_split(split_seed: int = SPLIT_SEED, n_cells: int = N_CELLS) -> dict[str, Any]:
    """The held-out half, drawn by :data:`SPLIT_RULE`; the content of the split file."""
    rng = np.random.default_rng(split_seed)
    holdout = sorted(int(i) for i in rng.choice(n_cells, n_cells // 2, replace=False))
    dev = [i for i in range(n_cells) if i not in set(holdout)]
    return {
        "master_seed": MASTER_SEED,
        "split_seed": split_seed,
        "n_cells": n_cells,
        "rule": SPLIT_RULE,
        "dev": dev,
        "holdout": holdout,
    }


def load_split(path: str | Path = SPLIT_FILE) -> dict[str, Any]:
    """Read the split file (written once with :func:`draw_split`), with a clear error if it is malformed."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: cannot read the stress split ({exc})") from None
    for key in ("master_seed", "split_seed", "n_cells", "rule", "dev", "holdout"):
        if key not in d:
            raise ValueError(f"{p}: missing key {key!r}")
    if sorted(d["dev"] + d["holdout"]) != list(range(d["n_cells"])):
        raise ValueError(f"{p}: dev and holdout must partition 0..{d['n_cells'] - 1}")
    return d


def select_cells(split: str = "dev", *, reduced: bool = False, split_file: str | Path = SPLIT_FILE) -> list[int]:
    """Cell indices of a half (``dev``, ``holdout``) or of ``all``; ``reduced``: the cheapest dev cells.

    The reduced form (CI) takes the ``REDUCED_N_CELLS`` dev cells with the fewest estimated
    pixel-samples, so it runs in minutes; it never takes held-out cells.
    """
    sp = load_split(split_file)
    if split not in ("dev", "holdout", "all"):
        raise ValueError(f"split must be dev, holdout or all, got {split!r}")
    if reduced:
        if split != "dev":
            raise ValueError("the reduced grid is made of dev cells only (--split dev)")
        cost = {i: estimated_pixel_samples(draw_cell(i, sp["master_seed"])) for i in sp["dev"]}
        return sorted(sorted(cost, key=lambda i: (cost[i], i))[:REDUCED_N_CELLS])
    return sorted(sp["dev"] + sp["holdout"]) if split == "all" else list(sp[split])


# ---------------------------------------------------------------------------------------------- inspection


@dataclass(frozen=True)
class RigKnowledge:
    """What the inspection of a cell knows: the rig, as a new user would describe it.

    Attributes
    ----------
    camera : CameraIntrinsics
        The camera file (sensor and lens).
    standoff_mm : float
        Camera centre to panel, mm.
    velocity_camera_m_s : tuple of float
        Commanded sweep velocity in the camera frame, m/s.
    hole_diameter_range_mm : (float, float)
        Expected hole sizes: smallest through hole to largest countersink diameter, mm.
    countersink_angle_deg : float
        Nominal included angle of the countersink cutter, deg: part of the hole spec, and what a sweep
        file gives as ``countersink_angle_deg`` (docs/rig-files.md); the depth ``(R - r) / tan(phi/2)``
        cannot be measured without it.
    hole_sizes : HoleSizes
        The hole sizes a user states in the sweep file (``hole_sizes_mm``, from the drawing: largest outer
        and smallest through diameter, closest pitch, deepest countersink), mm.
    panel_frame : IntensityFrame or None
        A measurement of the panel's radiance: an intensity (APS) frame of the sweep, read from the pixels that
        give the events (:mod:`countersink.radiance`); the depth budget's sensor-lag term then takes the
        photoreceptor bandwidth at each hole's measured intensities (:func:`radiance_results`). None (default):
        the lit panel's bandwidth, the results exactly as without the option.
    photoreceptor_cutoff_hz : float
        The camera's stated photoreceptor bandwidth at full intensity, Hz (what the frame's relative intensity
        scales).
    """

    camera: CameraIntrinsics
    standoff_mm: float
    velocity_camera_m_s: tuple[float, ...]
    hole_diameter_range_mm: tuple[float, float]
    countersink_angle_deg: float
    hole_sizes: HoleSizes
    panel_frame: IntensityFrame | None = None
    photoreceptor_cutoff_hz: float = DEFAULT_PHOTORECEPTOR_CUTOFF_HZ

    @property
    def flow_px_s(self) -> tuple[float, float]:
        """The commanded image flow, ``-F v / Z`` along x and y, px/s."""
        v = self.velocity_camera_m_s
        return tuple(-self.camera.focal_px * float(v[i]) * 1000.0 / self.standoff_mm for i in (0, 1))

    @property
    def flow_x_px_s(self) -> float:
        """The commanded image flow along x, px/s (what a cell's results are scored with)."""
        return self.flow_px_s[0]


def inspection_config(rig: RigKnowledge) -> InspectionConfig:
    """The InspectionConfig of a cell, from what the user states alone: the nominal angle and the hole sizes
    in mm; every pixel scale then follows from the camera, the standoff and the speed
    (:meth:`countersink.config.InspectionConfig.resolved`), as for a new user's sweep file."""
    return InspectionConfig(angle_deg=rig.countersink_angle_deg, hole_sizes=rig.hole_sizes)


def inspect_timed(
    events: np.ndarray, rig: RigKnowledge, config: InspectionConfig
) -> tuple[list[HoleResult], list[float]]:
    """Detect and fit one sweep as :func:`~countersink.pipeline.inspect_events` does; fit time per candidate.

    Returns
    -------
    results : list of HoleResult
        In sweep order.
    fit_ms : list of float
        Wall time of :func:`~countersink.pipeline.measure_candidate` for each candidate, ms.
    """
    det = HoleDetector(rig.camera, rig.velocity_camera_m_s, rig.standoff_mm, config)
    cands = det.feed(events) + det.finish()
    results, fit_ms = [], []
    for c in cands:
        t0 = time.perf_counter()
        results.append(measure_candidate(c, rig.camera, rig.standoff_mm, config))
        fit_ms.append((time.perf_counter() - t0) * 1e3)
    if rig.panel_frame is not None:
        results = radiance_results(cands, results, rig, config)
    order = np.argsort([r.hole_number for r in results], kind="stable")
    return [results[i] for i in order], fit_ms


def radiance_results(
    candidates: Sequence, results: Sequence[HoleResult], rig: RigKnowledge, config: InspectionConfig
) -> list[HoleResult]:
    """The results with the sensor-lag term at the panel's measured radiance (``rig.panel_frame``).

    Each measured countersink's bandwidth comes from the frame (:func:`countersink.radiance.frame_lag_cutoffs`:
    its own reading, or the sweep's slowest where it is not in the frame); its candidate is measured again with
    that bandwidth in the budget (the fit is deterministic: only ``u_depth_mm`` and ``U_depth_mm`` change). With
    no hole read in the frame the results stay as they were (the lit panel's bandwidth).
    """
    frame = rig.panel_frame
    if frame is None:
        return list(results)
    idx = [i for i, r in enumerate(results) if r.is_countersink and r.R_px > r.r_px > 0]
    cutoffs, _ = frame_lag_cutoffs(frame, [results[i] for i in idx], rig.flow_px_s, rig.photoreceptor_cutoff_hz)
    out = list(results)
    cam = rig.camera
    resolved = config.resolved(cam.focal_px, rig.standoff_mm)
    for i, f in zip(idx, cutoffs, strict=True):
        if f is None:
            continue
        inputs = replace(rig_budget_inputs(cam, resolved, 2.0 * results[i].r_mm), photoreceptor_cutoff_hz=f)
        out[i] = measure_candidate(candidates[i], cam, rig.standoff_mm, config, budget=inputs)
    return out


def split_holes(results: Sequence[HoleResult], ground_truth: dict, rig: RigKnowledge, hole_ids: Sequence[str]) -> int:
    """Target holes that two or more results report (one physical hole split into several).

    A result belongs to a hole when its centre, at its reference time, lies inside the hole's true outer
    circle there (the truth's centre at ``t_center_us`` moved by the commanded image flow ``-F v / Z``).
    """
    flow = np.asarray(rig.flow_px_s, float)  # px/s
    wanted = set(hole_ids)
    n = 0
    for h in ground_truth["holes"]:
        if h["hole_id"] not in wanted or not h["countersunk"] or h["t_covers_principal_point_us"] is None:
            continue
        c0 = np.asarray(h["center_px"], float)
        inside = 0
        for r in results:
            ctr = np.asarray(r.center_px, float)
            if not np.all(np.isfinite(ctr)):
                continue
            pred = c0 + flow * (float(r.t_ref_us) - float(h["t_center_us"])) * 1e-6
            inside += int(np.hypot(*(ctr - pred)) <= float(h["outer_radius_px"]))
        n += int(inside >= 2)
    return n


@dataclass
class StressRun:
    """Rows of a stress run (as written to the CSV files)."""

    cells: list[int]
    trials: int
    per_cell: list[dict[str, Any]] = field(default_factory=list)
    per_hole: list[dict[str, Any]] = field(default_factory=list)
    per_sweep: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    split_of: dict[int, str] = field(default_factory=dict)


def simulate_cell(cell: StressCell, trial: int, *, dvs_overrides: dict[str, float] | None = None):
    """Trial ``trial`` of a cell: its :class:`~countersink.simulation.sweep.SweepResult` and the part.

    ``dvs_overrides``: :class:`DvsParameters` fields set on top of the cell's sensor (the ablation study of
    ``benchmarks/stress_ablation.py``, e.g. ``{"cutoff_hz": 0.0}``); None (default): the cell's sensor as drawn.
    """
    wp = cell_workpiece(cell)
    x0, length = sweep_extent_mm(cell, wp)
    dvs = DvsParameters(
        theta_on=cell.theta,
        theta_off=cell.theta,
        theta_sigma=cell.theta_sigma,
        refractory_s=cell.refractory_s,
        shot_noise_rate_hz=cell.shot_noise_rate_hz,
        leak_rate_hz=cell.leak_rate_hz,
        jitter_s=cell.jitter_s,
        **(dvs_overrides or {}),
    )
    app = axes.appearance_for(
        cell.reflectance,
        cell.lighting,
        cell.standoff_mm,
        cone_shininess=cell.cone_shininess,
        outer_gap_arc_deg=cell.outer_gap_arc_deg,
        outer_gap_contrast=cell.outer_gap_contrast,
    )
    cfg = SweepConfig(
        workpiece=wp,
        speed_m_s=cell.speed_m_s,
        standoff_mm=cell.standoff_mm,
        camera=cell.camera,
        dvs=dvs,
        appearance=app,
        x_start_mm=x0,
        length_mm=length,
        seed=cell.seed + 1 + trial,
        part_seed=cell.seed,
        epoch_us=cell.epoch_us,
    )
    return simulate_sweep(cfg), wp


def sweep_frame(sim, sensor_seed: int) -> IntensityFrame:
    """The sweep's intensity frame, taken once, at the middle of the sweep (the middle of the robot's path, which
    the rig knows; the grid's holes are centred on it): :func:`countersink.simulation.aps.aps_frame` with the
    default APS readout, its noise seeded by ``[sensor_seed, APS_FRAME_STREAM]`` (apart from the events')."""
    t = sim.trajectory.t_us
    return aps_frame(sim, 0.5 * (float(t[0]) + float(t[-1])), np.random.default_rng([sensor_seed, APS_FRAME_STREAM]))


def rig_knowledge(cell: StressCell, sim, workpiece: Workpiece) -> RigKnowledge:
    """What a user states about the cell's rig: camera file, standoff, commanded velocity, hole sizes and
    countersink angle (nominal)."""
    sizes = [h.through_diameter_mm for h in workpiece.holes] + [
        h.countersink_outer_diameter_mm for h in workpiece.holes if h.countersink_outer_diameter_mm is not None
    ]
    md = sim.metadata
    angles = {h.countersink_angle_deg for h in workpiece.countersinks}
    if len(angles) != 1:
        raise ValueError(f"workpiece {workpiece.workpiece_id}: countersinks of several angles {sorted(angles)}")
    return RigKnowledge(
        md.camera,
        float(md.sweep.standoff_mm),
        tuple(float(v) for v in md.sweep.velocity_camera_m_s),
        (float(min(sizes)), float(max(sizes))),
        float(angles.pop()),
        HoleSizes.from_workpiece(workpiece),
    )


def run_cell(
    cell: StressCell,
    trials: int,
    run: StressRun,
    log: Callable[[str], None] | None = None,
    *,
    warm_up: bool = False,
    dvs_overrides: dict[str, float] | None = None,
    panel_frame: bool = False,
) -> None:
    """Simulate, inspect and score every trial of a cell; append its rows to ``run``.

    ``warm_up`` inspects the first sweep once untimed before timing it (numba compilation); ``dvs_overrides``
    goes to :func:`simulate_cell`; ``panel_frame`` gives the inspection an intensity frame of each sweep
    (:func:`sweep_frame`) as its measurement of the panel's radiance (``RigKnowledge.panel_frame``; default
    False: none, the rows exactly as without the option).
    """
    wp = cell_workpiece(cell)
    ids = [h.hole_id for h in wp.countersinks]
    key = {"cell": cell.index, "split": run.split_of.get(cell.index, "")}
    fit_all: list[float] = []
    sweeps = []
    t_cell = time.perf_counter()
    for k in range(trials):
        t0 = time.perf_counter()
        sim, _ = simulate_cell(cell, k, dvs_overrides=dvs_overrides)
        t_sim = time.perf_counter() - t0
        rig = rig_knowledge(cell, sim, wp)
        if panel_frame:
            rig = replace(rig, panel_frame=sweep_frame(sim, cell.seed + 1 + k))
        cfg = inspection_config(rig)
        if warm_up and k == 0:
            inspect_timed(sim.events, rig, cfg)
        t1 = time.perf_counter()
        results, fit_ms = inspect_timed(sim.events, rig, cfg)
        t_insp = time.perf_counter() - t1
        flow_x = rig.flow_x_px_s
        sc = score_sweep(results, sim.ground_truth, rig.camera, flow_x, hole_ids=ids)
        n_split = split_holes(results, sim.ground_truth, rig, ids)
        fit_all += fit_ms
        row = {
            **key,
            "trial": k,
            "seed": cell.seed + 1 + k,
            **sc.summary(),
            "n_split": n_split,
            "n_events": len(sim.events),
            "events_sha256": hashlib.sha256(sim.events.tobytes()).hexdigest()[:16],
            "sim_s": round(t_sim, 3),
            "inspect_s": round(t_insp, 3),
            "n_fits": len(fit_ms),
            "fit_ms_mean": float(np.mean(fit_ms)) if fit_ms else float("nan"),
            "fit_ms_max": float(np.max(fit_ms)) if fit_ms else float("nan"),
        }
        run.per_sweep.append(row)
        sweeps.append(row)
        for h in sc.holes:
            run.per_hole.append(
                {
                    **key,
                    "trial": k,
                    "hole_id": h.hole_id,
                    "detected": int(h.detected),
                    "measured": int(h.measured),
                    "misclassified": int(h.misclassified),
                    "true_depth_mm": h.true_depth_mm,
                    "depth_mm": h.depth_mm,
                    "depth_error_mm": h.depth_error_mm,
                    "U_depth_mm": h.U_depth_mm,
                    "vouched": int(h.vouched),
                    "r_error_mm": h.r_error_mm,
                    "R_error_mm": h.R_error_mm,
                }
            )
    run.per_cell.append(
        cell_row(
            cell,
            sweeps,
            [r for r in run.per_hole if r["cell"] == cell.index],
            fit_all,
            time.perf_counter() - t_cell,
            key["split"],
        )
    )
    if log is not None:
        log(f"{cell.short()}: {time.perf_counter() - t_cell:.1f} s")


def cell_row(
    cell: StressCell, sweeps: list[dict], holes: list[dict], fit_ms: list[float], wall_s: float, split: str
) -> dict[str, Any]:
    """The per-cell row: the cell's axes, then counts and statistics pooled over its trials."""
    e = np.array([h["depth_error_mm"] for h in holes if h["measured"]], dtype=float)
    sig = []
    for hid in dict.fromkeys(h["hole_id"] for h in holes):
        d = np.array([h["depth_mm"] for h in holes if h["hole_id"] == hid and h["measured"]], dtype=float)
        if d.size >= 2:
            sig.append(float(np.std(d, ddof=1)))
    axes_row = {f.name: getattr(cell, f.name) for f in fields(cell)}
    axes_row["px_per_mm"] = cell.px_per_mm
    nan = float("nan")
    return {
        "cell": cell.index,
        "split": split,
        **{k: v for k, v in axes_row.items() if k != "index"},
        "trials": len(sweeps),
        **{
            k: int(sum(s[k] for s in sweeps))
            for k in (
                "n_target",
                "n_detected",
                "n_measured",
                "n_missed",
                "n_split",
                "n_duplicates",
                "n_false",
                "n_misclassified",
                "n_results",
                "n_events",
            )
        },
        "depth_bias_mm": float(e.mean()) if e.size else nan,
        "sigma_d_mm": float(np.mean(sig)) if sig else nan,
        "depth_rmse_mm": float(np.sqrt(np.mean(e**2))) if e.size else nan,
        "depth_max_abs_mm": float(np.abs(e).max()) if e.size else nan,
        "fit_ms_mean": float(np.mean(fit_ms)) if fit_ms else nan,
        "fit_ms_max": float(np.max(fit_ms)) if fit_ms else nan,
        "sim_s": float(sum(s["sim_s"] for s in sweeps)),
        "inspect_s": float(sum(s["inspect_s"] for s in sweeps)),
        "wall_s": wall_s,
    }


def run_stress(
    cells: Sequence[int],
    *,
    trials: int = TRIALS,
    split_file: str | Path = SPLIT_FILE,
    log: Callable[[str], None] | None = None,
    warm_up: bool = True,
    panel_frame: bool = False,
) -> StressRun:
    """Run the given cells; ``warm_up`` inspects the first sweep once untimed (numba compilation).

    Parameters
    ----------
    cells : sequence of int
        Cell indices (see :func:`select_cells`).
    trials : int
        Sweeps per cell (same part, different sensor seeds); sigma_d needs two.
    split_file : path
    log : callable, optional
        Receives one line per cell.
    warm_up : bool
        Compile the inspection kernels before timing (else the first cell's fit time holds compilation).
    panel_frame : bool
        Give each sweep's inspection its intensity frame (:func:`run_cell`).
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    sp = load_split(split_file)
    run = StressRun(list(cells), trials)
    run.split_of = {i: "dev" for i in sp["dev"]} | {i: "holdout" for i in sp["holdout"]}
    bad = [i for i in cells if i not in run.split_of]
    if bad:
        raise ValueError(f"cells {bad} are not in the split file {split_file} (0..{sp['n_cells'] - 1})")
    t0 = time.perf_counter()
    for n, i in enumerate(cells):
        run_cell(draw_cell(i, sp["master_seed"]), trials, run, log, warm_up=warm_up and n == 0, panel_frame=panel_frame)
    run.wall_s = time.perf_counter() - t0
    return run


# ---------------------------------------------------------------------------------------------- report


def half_totals(rows: list[dict[str, Any]], per_hole: list[dict[str, Any]], max_speed_m_s: float = math.inf) -> dict:
    """Counts summed and depth statistics pooled over the cells ``rows`` with speed <= ``max_speed_m_s``."""
    sel = [r for r in rows if r["speed_m_s"] <= max_speed_m_s]
    cells = {r["cell"] for r in sel}
    e = np.array([h["depth_error_mm"] for h in per_hole if h["cell"] in cells and h["measured"]], dtype=float)
    sig = np.array([r["sigma_d_mm"] for r in sel if math.isfinite(r["sigma_d_mm"])])
    fit = np.array([r["fit_ms_max"] for r in sel if math.isfinite(r["fit_ms_max"])])
    out: dict[str, Any] = {"n_cells": len(sel)}
    for k in ("n_target", "n_detected", "n_measured", "n_split", "n_duplicates", "n_false", "n_misclassified"):
        out[k] = int(sum(r[k] for r in sel))
    out["depth_bias_mm"] = float(e.mean()) if e.size else float("nan")
    out["depth_rmse_mm"] = float(np.sqrt(np.mean(e**2))) if e.size else float("nan")
    out["sigma_d_max_mm"] = float(sig.max()) if sig.size else float("nan")
    out["fit_ms_max"] = float(fit.max()) if fit.size else float("nan")
    return out


def targets_met(rows: list[dict[str, Any]], per_hole: list[dict[str, Any]]) -> dict[str, bool]:
    """The issue's targets on one half: detection 100 %, 0 split / duplicate / misclassified / false,
    sigma_d <= 0.006 mm and |bias| <= 0.010 mm in every cell (all up to 1 m/s); fit <= 3 ms in every cell."""
    t = half_totals(rows, per_hole, TARGET_SPEED_LIMIT_M_S)
    slow = [r for r in rows if r["speed_m_s"] <= TARGET_SPEED_LIMIT_M_S]
    finite = lambda v: math.isfinite(v)  # noqa: E731
    return {
        "detection 100 %": t["n_target"] > 0 and t["n_detected"] == t["n_target"],
        "measured 100 %": t["n_target"] > 0 and t["n_measured"] == t["n_target"],
        "0 splits": t["n_split"] == 0,
        "0 duplicates": t["n_duplicates"] == 0,
        "0 misclassified": t["n_misclassified"] == 0,
        "0 false": t["n_false"] == 0,
        "sigma_d <= 0.006 mm": bool(slow) and all(finite(r["sigma_d_mm"]) and r["sigma_d_mm"] <= 0.006 for r in slow),
        "|bias| <= 0.010 mm": bool(slow)
        and all(finite(r["depth_bias_mm"]) and abs(r["depth_bias_mm"]) <= 0.010 for r in slow),
        "fit <= 3 ms per hole": bool(rows) and all(finite(r["fit_ms_max"]) and r["fit_ms_max"] <= 3.0 for r in rows),
    }


#: categorical views of the cells in the report's per-axis table: (label, value of a per-cell row)
BREAKDOWN_AXES: tuple[tuple[str, Callable[[dict], str]], ...] = (
    ("sensor", lambda r: str(r["sensor"])),
    ("lens", lambda r: f"{r['lens_mm']:g} mm"),
    ("lighting", lambda r: str(r["lighting"])),
    ("finish", lambda r: str(r["reflectance"])),
    ("layout", lambda r: str(r["layout"])),
    ("angle", lambda r: f"{r['angle_deg']:g} deg"),
    ("outer-edge gap", lambda r: "yes" if r["outer_gap_arc_deg"] else "no"),
    ("epoch offset", lambda r: "yes" if r["epoch_us"] else "no"),
    ("speed", lambda r: _speed_band(float(r["speed_m_s"]))),
)


def _speed_band(v: float) -> str:
    return "<= 0.2 m/s" if v <= 0.2 else ("0.2-1 m/s" if v <= 1.0 else "> 1 m/s")


def axis_breakdown_markdown(rows: list[dict[str, Any]], per_hole: list[dict[str, Any]]) -> list[str]:
    """Markdown lines: the half's counts and depth RMSE pooled per value of each categorical axis."""
    lines = [
        "| axis | value | cells | detected | measured | split | dup. | misclass. | false | RMSE mm |",
        "|---" * 10 + "|",
    ]
    for label, key in BREAKDOWN_AXES:
        for value in sorted({key(r) for r in rows}):
            sel = [r for r in rows if key(r) == value]
            t = half_totals(sel, [h for h in per_hole if h["cell"] in {r["cell"] for r in sel}])
            lines.append(
                f"| {label} | {value} | {t['n_cells']} | {t['n_detected']}/{t['n_target']} "
                f"| {t['n_measured']} | {t['n_split']} | {t['n_duplicates']} | {t['n_misclassified']} "
                f"| {t['n_false']} "
                f"| {_f(t['depth_rmse_mm'], 4)} |"
            )
    return lines + [""]


def summary_markdown(run: StressRun) -> str:
    """The stress report: one section per half (dev, holdout), each with its cells and totals."""
    n_sw = len(run.per_sweep)
    lines = [
        "# Stress grid on simulated sweeps",
        "",
        f"- generated {time.strftime('%Y-%m-%d %H:%M:%S')}, commit `{_git_commit()}`",
        f"- {_versions()}",
        f"- master seed {MASTER_SEED}, split seed {SPLIT_SEED}; {len(run.cells)} cells x {run.trials} trials "
        f"= {n_sw} sweeps in {run.wall_s:.0f} s ({run.wall_s / max(len(run.cells), 1):.1f} s per cell)",
        "- counts pooled over each cell's trials; depth error = reported - as made (mm); sigma_d: mean over the "
        "cell's holes of the std over trials; fit: ms per candidate (mean / max)",
        "",
    ]
    for half in ("dev", "holdout"):
        rows = [r for r in run.per_cell if r["split"] == half]
        if not rows:
            continue
        ph = [h for h in run.per_hole if h["split"] == half]
        lines += [
            f"## {half} cells",
            "",
            "| cell | sensor | lens mm | standoff mm | px/mm | m/s | layout | d mm | angle | depth mm | light "
            "| finish | gap | epoch | detected | measured | split | dup. | misclass. | false | bias mm "
            "| sigma_d mm | RMSE mm | fit ms/hole | s |",
            "|---" * 25 + "|",
        ]
        for r in rows:
            gap = f"{r['outer_gap_arc_deg']:.0f}deg x{r['outer_gap_contrast']:.2f}" if r["outer_gap_arc_deg"] else "-"
            lines.append(
                f"| {r['cell']} | {r['sensor']} | {r['lens_mm']:g} | {r['standoff_mm']:.0f} | {r['px_per_mm']:.1f} "
                f"| {r['speed_m_s']:.2f} | {r['layout']} | {r['hole_diameter_mm']:.2f} | {r['angle_deg']:g} "
                f"| {r['depth_mm']:.2f} | {r['lighting']} | {r['reflectance']} | {gap} "
                f"| {'yes' if r['epoch_us'] else '-'} "
                f"| {r['n_detected']}/{r['n_target']} | {r['n_measured']} | {r['n_split']} | {r['n_duplicates']} "
                f"| {r['n_misclassified']} | {r['n_false']} | {_f(r['depth_bias_mm'], 4, True)} "
                f"| {_f(r['sigma_d_mm'], 4)} | {_f(r['depth_rmse_mm'], 4)} "
                f"| {_f(r['fit_ms_mean'], 1)} / {_f(r['fit_ms_max'], 1)} | {r['wall_s']:.0f} |"
            )
        lines += [
            "",
            "| speeds | cells | detected | measured | split | dup. | misclass. | false | bias mm | RMSE mm "
            "| max sigma_d mm | max fit ms |",
            "|---" * 12 + "|",
        ]
        for label, vmax in ((f"<= {TARGET_SPEED_LIMIT_M_S:g} m/s", TARGET_SPEED_LIMIT_M_S), ("all", math.inf)):
            t = half_totals(rows, ph, vmax)
            lines.append(
                f"| {label} | {t['n_cells']} | {t['n_detected']}/{t['n_target']} | {t['n_measured']} | {t['n_split']} "
                f"| {t['n_duplicates']} | {t['n_misclassified']} | {t['n_false']} | {_f(t['depth_bias_mm'], 4, True)} "
                f"| {_f(t['depth_rmse_mm'], 4)} | {_f(t['sigma_d_max_mm'], 4)} | {_f(t['fit_ms_max'], 1)} |"
            )
        met = targets_met(rows, ph)
        lines += [
            "",
            "Targets (issue 12): " + "; ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in met.items()),
            "",
        ]
        lines += axis_breakdown_markdown(rows, ph)
        if half == "dev":  # the uncertainty is checked on the development half only (docs/uncertainty.md)
            from countersink.evaluation.coverage import coverage_markdown, coverage_rows

            lines += [
                "",
                "Coverage of the expanded depth uncertainty U (k = 2): measured countersinks with "
                "|error| <= U, per cell (target 90-98 %)",
                "",
                coverage_markdown(coverage_rows(ph, ("cell",)), ("cell",)),
                "",
            ]
    return "\n".join(lines) + "\n"


def write_stress_outputs(run: StressRun, out_dir: str | Path) -> dict[str, Path]:
    """Write ``stress_summary.md``, ``stress_per_cell.csv``, ``stress_per_sweep.csv``, ``stress_per_hole.csv``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "per_cell": out / "stress_per_cell.csv",
        "per_sweep": out / "stress_per_sweep.csv",
        "per_hole": out / "stress_per_hole.csv",
        "summary": out / "stress_summary.md",
        "run": out / "stress_run.json",
    }
    _write_csv(paths["per_cell"], run.per_cell)
    _write_csv(paths["per_sweep"], run.per_sweep)
    _write_csv(paths["per_hole"], run.per_hole)
    paths["run"].write_text(
        json.dumps(
            {
                "cells": run.cells,
                "trials": run.trials,
                "wall_s": run.wall_s,
                "master_seed": MASTER_SEED,
                "split_seed": SPLIT_SEED,
                "commit": _git_commit(),
            },
            indent=1,
        )
    )
    paths["summary"].write_text(summary_markdown(run))
    return paths


def cell_dict(cell: StressCell) -> dict[str, Any]:
    """The cell's axes as a plain dict (for logs and files)."""
    return asdict(cell)
