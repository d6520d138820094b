"""Simulate a sweep: events from a trajectory over a workpiece, with ground truth kept apart.

The simulation renders the pixels of a region of interest (by default a band of rows around the hole
line, wide enough for the largest hole, the drift and a margin; ``full_frame=True`` renders all rows)
at time samples spaced so that the image moves at most ``max_step_px`` between samples, runs the DVS model
on every pixel, and adds sensor noise over the whole sensor. Everything is seeded: the same
configuration and seed give the same events, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from countersink.camera import CameraIntrinsics, default_camera
from countersink.events import EVENT_DTYPE
from countersink.metadata import RecordingMetadata, SweepInfo
from countersink.simulation.dvs import DvsParameters, events_kernel, noise_events
from countersink.simulation.scene import MAX_TILT_DEG, Appearance, SceneArrays, build_scene
from countersink.simulation.trajectory import Trajectory, linear_sweep
from countersink.workpiece import ManufacturingScatter, TrueHole, Workpiece, draw_true_holes

#: Largest panel tilt the simulator takes, degrees: across the 48 mm field of view at 90 mm the standoff then
#: varies by 8.5 mm, beyond the standoff search of :mod:`countersink.standoff` at the image's edges.
MAX_PANEL_TILT_DEG = 10.0


@dataclass(frozen=True)
class SweepConfig:
    """What to simulate.

    Attributes
    ----------
    workpiece : Workpiece
    speed_m_s : float
        Nominal sweep speed along the hole line.
    standoff_mm : float
        Camera height above the panel (the paper: 90 mm).
    camera : CameraIntrinsics
    dvs : DvsParameters
    appearance : Appearance
    scatter : ManufacturingScatter or None
        Manufacturing scatter of the true dimensions; None keeps them exactly nominal.
    x_start_mm, length_mm : float or None
        Sweep start and length along X; default: the whole panel (1.5 m in 3 s at 0.5 m/s, as the paper).
    line_y_mm : float or None
        Y of the sweep line; default: the mean Y of the holes.
    speed_ripple, lateral_drift_mm : float
        Robot tracking error (see :func:`~countersink.simulation.trajectory.linear_sweep`).
    full_frame : bool
        Render every row instead of the band around the hole line.
    roi_margin_px : int
        Extra rows above and below the band.
    max_step_px : float
        Largest image motion between two render samples.
    chunk_samples : int
        Render samples per kernel call (memory vs. overhead).
    seed : int
        Seeds everything random: sensor (thresholds, noise, jitter), trajectory, texture and, unless
        ``part_seed`` is set, the manufacturing scatter.
    part_seed : int or None
        Seeds the manufacturing scatter alone (the as-made part), so repeated trials with different
        ``seed`` see the same physical holes; None (default): drawn from ``seed`` as before.
    hole_tilts : tuple of (str, float, float)
        Holes drilled off the panel normal: ``(hole_id, tilt_deg, azimuth_deg)``, the hole axis tilted by
        ``tilt_deg`` from the normal towards the panel direction ``azimuth_deg`` (from +X towards +Y): the
        countersink cone and its bore are coaxial about the tilted axis through the hole's position on the
        surface (:func:`countersink.simulation.scene.build_scene`). Only countersinks are tilted. Empty (default):
        every hole perpendicular, the scene and the events exactly as without the option.
    panel_tilt_deg, panel_tilt_azimuth_deg : float
        The whole panel tilted by ``panel_tilt_deg`` (in [0, :data:`MAX_PANEL_TILT_DEG`]) about its reference
        point (``panel_pivot_mm``), so that it falls away from the camera (the standoff grows)
        towards the panel direction ``panel_tilt_azimuth_deg`` (from +X towards +Y): the holes, the texture and
        the cones stay on the panel, which is the plane Z = 0 of its own frame, and the camera's path (the linear
        sweep, or the ``trajectory`` given) is a path in the untilted (robot's) frame, re-expressed in the
        panel's (:func:`tilt_panel`). Each hole's true standoff is its ground truth's ``standoff_at_center_mm``.
        0 (default): the trajectory, the scene and the events exactly as without the option.
    panel_pivot_mm : tuple of 2 floats or None
        The panel point (X, Y) a tilted panel turns about, mm: it stays where the untilted panel has it, so the
        standoff there is the camera's height. None (default): the sweep's reference point,
        :func:`panel_reference_mm` (below the camera at the sweep's middle). Several sweeps of one panel (passes
        over its rows) share a pivot to see one plane.
    epoch_us : int
        Offset added to every timestamp of the recording and of the ground truth, microseconds. Real
        cameras stamp events with wall-clock time (Unix epoch in us: about 1.7e15 in 2024, as the
        DVXplorer's and Metavision's AEDAT4 / RAW files do); 0 (default) starts the sweep at t = 0. The
        trajectory keeps its own time base (it starts at 0).
    """

    workpiece: Workpiece
    speed_m_s: float = 0.5
    standoff_mm: float = 90.0
    camera: CameraIntrinsics = field(default_factory=default_camera)
    dvs: DvsParameters = field(default_factory=DvsParameters)
    appearance: Appearance = field(default_factory=Appearance)
    scatter: ManufacturingScatter | None = field(default_factory=ManufacturingScatter)
    x_start_mm: float | None = None
    length_mm: float | None = None
    line_y_mm: float | None = None
    speed_ripple: float = 0.0
    lateral_drift_mm: float = 0.0
    full_frame: bool = False
    roi_margin_px: int = 6
    max_step_px: float = 0.5
    chunk_samples: int = 256
    seed: int = 0
    part_seed: int | None = None
    epoch_us: int = 0
    hole_tilts: tuple[tuple[str, float, float], ...] = ()
    panel_tilt_deg: float = 0.0
    panel_tilt_azimuth_deg: float = 0.0
    panel_pivot_mm: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not (0.0 <= float(self.panel_tilt_deg) <= MAX_PANEL_TILT_DEG and math.isfinite(self.panel_tilt_azimuth_deg)):
            raise ValueError(
                f"SweepConfig.panel_tilt_deg must be in [0, {MAX_PANEL_TILT_DEG}] deg and panel_tilt_azimuth_deg "
                f"finite, got {self.panel_tilt_deg!r}, {self.panel_tilt_azimuth_deg!r}"
            )
        if self.panel_pivot_mm is not None and not (
            len(self.panel_pivot_mm) == 2 and all(math.isfinite(float(c)) for c in self.panel_pivot_mm)
        ):
            raise ValueError(f"SweepConfig.panel_pivot_mm must be None or 2 finite mm, got {self.panel_pivot_mm!r}")
        if not isinstance(self.epoch_us, int | np.integer) or not 0 <= int(self.epoch_us) < 2**62:
            raise ValueError(f"SweepConfig.epoch_us must be an integer in [0, 2**62) us, got {self.epoch_us!r}")
        ids = {h.hole_id for h in self.workpiece.holes}
        for entry in self.hole_tilts:
            if len(entry) != 3 or entry[0] not in ids:
                raise ValueError(f"SweepConfig.hole_tilts: {entry!r} is not (hole_id of this workpiece, tilt, azimuth)")
            if not (0.0 <= float(entry[1]) <= MAX_TILT_DEG and math.isfinite(float(entry[2]))):
                raise ValueError(
                    f"SweepConfig.hole_tilts: hole {entry[0]}: tilt must be in [0, {MAX_TILT_DEG}] deg and the "
                    f"azimuth finite, got {entry[1]!r}, {entry[2]!r}"
                )

    def tilts_for(self, true_holes: list[TrueHole]) -> list[tuple[float, float]]:
        """(tilt, azimuth) in degrees of each hole, in the order of ``true_holes`` ((0, 0) unless listed)."""
        by_id = {h: (float(t), float(a)) for h, t, a in self.hole_tilts}
        return [by_id.get(th.hole.hole_id, (0.0, 0.0)) for th in true_holes]


@dataclass
class SweepResult:
    """Events (time-sorted, :data:`~countersink.events.EVENT_DTYPE`), metadata, and the ground truth.

    ``trajectory`` is the camera's path in the panel's frame (for a tilted panel, the path given or planned,
    re-expressed by :func:`tilt_panel`), so :func:`project_panel_points` of it projects the panel's points.
    ``scene`` is the scene the events were rendered from (:func:`countersink.simulation.aps.aps_frame` renders
    an intensity frame of it).
    """

    events: np.ndarray
    metadata: RecordingMetadata
    ground_truth: dict
    trajectory: Trajectory
    true_holes: list[TrueHole]
    roi_rows: tuple[int, int]
    n_render_samples: int
    scene: SceneArrays | None = None


def sweep_trajectory(config: SweepConfig, rng: np.random.Generator) -> Trajectory:
    """The linear sweep a configuration describes."""
    wp = config.workpiece
    x0 = 0.0 if config.x_start_mm is None else config.x_start_mm
    length = wp.length_mm if config.length_mm is None else config.length_mm
    y = config.line_y_mm if config.line_y_mm is not None else float(np.mean([h.y_mm for h in wp.holes]))
    return linear_sweep(
        (x0, y),
        length,
        config.speed_m_s,
        standoff_mm=config.standoff_mm,
        speed_ripple=config.speed_ripple,
        lateral_drift_mm=config.lateral_drift_mm,
        rng=rng,
    )


def panel_reference_mm(trajectory: Trajectory) -> np.ndarray:
    """The sweep's reference point (X, Y, 0), mm: below the camera at the trajectory's middle instant.

    A tilted panel (``SweepConfig.panel_tilt_deg``) turns about it, so the standoff there is the camera's height.
    """
    pos, _ = trajectory.poses_at(np.array([0.5 * (trajectory.t_us[0] + trajectory.t_us[-1])]))
    return np.array([pos[0, 0], pos[0, 1], 0.0])


def tilt_panel(
    trajectory: Trajectory, tilt_deg: float, azimuth_deg: float, pivot_mm: np.ndarray | None = None
) -> Trajectory:
    """The camera's path re-expressed in the frame of a panel tilted about ``pivot_mm`` ((X, Y, 0), mm; default
    :func:`panel_reference_mm`).

    The panel's normal is the untilted one turned by ``tilt_deg`` about the in-plane axis perpendicular to the
    azimuth, ``Q e_Z = (sin t cos a, sin t sin a, cos t)``, so a panel point at distance ``d`` from the reference
    point towards the azimuth lies ``d sin t`` below the untilted plane. A camera pose ``(c, R)`` in the untilted
    frame is ``(Q^T (c - p_ref) + p_ref, Q^T R)`` in the panel's; the renderer then sees its plane Z = 0 tilted.
    """
    from scipy.spatial.transform import Rotation

    t, a = math.radians(tilt_deg), math.radians(azimuth_deg)
    q = Rotation.from_rotvec(t * np.array([-math.sin(a), math.cos(a), 0.0]))
    ref = panel_reference_mm(trajectory) if pivot_mm is None else np.asarray(pivot_mm, dtype=np.float64)
    pos = (trajectory.position_mm - ref) @ q.as_matrix() + ref  # row vectors: Q^T (c - p_ref)
    return Trajectory(trajectory.t_us, pos, q.inv() * trajectory.rotation)


def _roi_rows(config: SweepConfig, trajectory: Trajectory, true_holes: list[TrueHole]) -> tuple[int, int]:
    cam = config.camera
    if config.full_frame or not true_holes:
        return 0, cam.height_px
    if config.panel_tilt_deg > 0.0:
        return _roi_rows_projected(config, trajectory, true_holes)
    z_min = float(trajectory.position_mm[:, 2].min())
    f_over_z = cam.fy_px / z_min
    ys = np.array([h.y_mm for h in true_holes])
    r_max = max(h.outer_radius_mm for h in true_holes)
    cam_y = trajectory.position_mm[:, 1]
    # camera y axis is -Y of the panel: row = cy - (Y - Y_cam) F / Z
    v_lo = cam.cy_px - (ys.max() + r_max - cam_y.min()) * f_over_z
    v_hi = cam.cy_px - (ys.min() - r_max - cam_y.max()) * f_over_z
    r0 = max(int(math.floor(v_lo)) - config.roi_margin_px, 0)
    r1 = min(int(math.ceil(v_hi)) + config.roi_margin_px + 1, cam.height_px)
    return r0, r1


def _roi_rows_projected(config: SweepConfig, trajectory: Trajectory, true_holes: list[TrueHole]) -> tuple[int, int]:
    """The band of rows of :func:`_roi_rows` for a camera that is not square to the panel: each hole's outermost
    points projected over the sweep, the rows they take while in view."""
    cam = config.camera
    r_max = max(h.outer_radius_mm for h in true_holes)
    offsets = np.array([[0.0, 0.0], [r_max, 0.0], [-r_max, 0.0], [0.0, r_max], [0.0, -r_max]])
    pts = np.array([[h.x_mm + dx, h.y_mm + dy, 0.0] for h in true_holes for dx, dy in offsets])
    t = np.linspace(trajectory.t_us[0], trajectory.t_us[-1], 2001)
    uv, z = project_panel_points(trajectory, cam, t, pts)
    seen = (z > 0) & (uv[..., 0] >= 0) & (uv[..., 0] <= cam.width_px - 1)
    if not seen.any():
        return 0, cam.height_px
    v = uv[..., 1][seen]
    r0 = max(int(math.floor(v.min())) - config.roi_margin_px, 0)
    r1 = min(int(math.ceil(v.max())) + config.roi_margin_px + 1, cam.height_px)
    return (r0, r1) if r0 < r1 else (0, cam.height_px)


def _sample_times_s(config: SweepConfig, trajectory: Trajectory) -> np.ndarray:
    t = trajectory.t_us.astype(float) * 1e-6
    pos = trajectory.position_mm
    v = np.linalg.norm(np.diff(pos, axis=0), axis=1) / np.diff(t)  # mm/s
    img_speed = float(v.max()) * config.camera.focal_px / float(pos[:, 2].min())  # px/s
    dt = 1e-3 if img_speed <= 0 else min(config.max_step_px / img_speed, 1e-3)
    n = int(math.ceil((t[-1] - t[0]) / dt)) + 1
    return t[0] + np.arange(n) * dt


def simulate_sweep(config: SweepConfig, trajectory: Trajectory | None = None, *, progress: bool = False) -> SweepResult:
    """Simulate the events of one sweep and its ground truth.

    Parameters
    ----------
    config : SweepConfig
    trajectory : Trajectory, optional
        Camera poses to follow instead of the configuration's linear sweep (e.g. from robot kinematics).
    progress : bool
        Show a tqdm progress bar.
    """
    rng = np.random.default_rng(config.seed)
    rng_parts, rng_traj, rng_scene, rng_pix, rng_noise, rng_jit = rng.spawn(6)
    if config.part_seed is not None:
        rng_parts = np.random.default_rng(config.part_seed)
    true_holes = draw_true_holes(config.workpiece, rng_parts if config.scatter else None, config.scatter)
    traj = trajectory if trajectory is not None else sweep_trajectory(config, rng_traj)
    panel_truth = {}
    if config.panel_tilt_deg > 0.0:  # listed only where set: an untilted sweep's truth unchanged
        pivot = config.panel_pivot_mm
        ref = panel_reference_mm(traj) if pivot is None else np.array([float(pivot[0]), float(pivot[1]), 0.0])
        c_mid, _ = traj.poses_at(np.array([0.5 * (traj.t_us[0] + traj.t_us[-1])]))
        panel_truth = {
            "panel_tilt_deg": float(config.panel_tilt_deg),
            "panel_tilt_azimuth_deg": float(config.panel_tilt_azimuth_deg),
            "panel_reference_mm": [float(ref[0]), float(ref[1])],
            # the camera's height at the sweep's middle above the untilted panel, which the tilted one meets at
            # the pivot: the standoff at the pivot of a camera moving parallel to the untilted panel
            "panel_standoff_at_reference_mm": float(c_mid[0, 2]),
        }
        traj = tilt_panel(traj, config.panel_tilt_deg, config.panel_tilt_azimuth_deg, ref)
    tilts = config.tilts_for(true_holes) if config.hole_tilts else None
    scene = build_scene(true_holes, config.appearance, rng_scene, tilts)
    cam = config.camera
    r0, r1 = _roi_rows(config, traj, true_holes)
    rows, cols = r1 - r0, cam.width_px
    vv, uu = np.mgrid[r0:r1, 0:cols]
    rays = np.ascontiguousarray(cam.pixel_rays(uu, vv).reshape(rows, cols, 3))

    p = config.dvs
    thr_on = np.maximum(rng_pix.normal(p.theta_on, p.theta_sigma, (rows, cols)), 0.01)
    thr_off = np.maximum(rng_pix.normal(p.theta_off, p.theta_sigma, (rows, cols)), 0.01)
    state = {
        "ref": np.zeros((rows, cols)),
        "lp": np.zeros((rows, cols)),
        "lp_prev_t": np.zeros((rows, cols)),
        "blocked": np.full((rows, cols), -1.0),
        "started": np.zeros((rows, cols), dtype=np.bool_),
    }
    times = _sample_times_s(config, traj)
    chunks = range(0, len(times), config.chunk_samples)
    if progress:
        from tqdm import tqdm

        chunks = tqdm(chunks, unit="chunk", desc=f"simulate {config.workpiece.workpiece_id}")
    cap = 256
    parts: list[tuple[np.ndarray, ...]] = []
    for k0 in chunks:
        t_chunk = times[k0 : k0 + config.chunk_samples]
        pos, rmats = traj.poses_at(t_chunk * 1e6)
        while True:
            saved = {k: v.copy() for k, v in state.items()}
            out_t = np.empty((rows, cap))
            out_x = np.empty((rows, cap), dtype=np.uint16)
            out_y = np.empty((rows, cap), dtype=np.uint16)
            out_p = np.empty((rows, cap), dtype=np.int8)
            out_n = np.zeros(rows, dtype=np.int64)
            _run_kernel(
                t_chunk,
                pos,
                rmats,
                rays,
                r0,
                cam,
                scene,
                thr_on,
                thr_off,
                state,
                p,
                cap,
                out_t,
                out_x,
                out_y,
                out_p,
                out_n,
            )
            if out_n.max(initial=0) <= cap:
                break
            state = saved  # buffer too small for this chunk: redo it with room to spare
            cap = int(out_n.max() * 1.5) + 16
        valid = np.arange(cap)[None, :] < out_n[:, None]
        parts.append((out_t[valid], out_x[valid], out_y[valid], out_p[valid]))

    nt, nx, ny, npol = noise_events(p, cam.width_px, cam.height_px, times[0], times[-1], rng_noise)
    t_all = np.concatenate([q[0] for q in parts] + [nt])
    events = np.empty(len(t_all), dtype=EVENT_DTYPE)
    jitter = rng_jit.normal(0.0, p.jitter_s, len(t_all)) if p.jitter_s > 0 else 0.0
    events["t"] = np.floor((t_all + p.latency_s + jitter) * 1e6).astype(np.int64)
    if config.epoch_us:
        events["t"] += np.int64(config.epoch_us)
    events["x"] = np.concatenate([q[1] for q in parts] + [nx.astype(np.uint16)])
    events["y"] = np.concatenate([q[2] for q in parts] + [ny.astype(np.uint16)])
    events["p"] = np.concatenate([q[3] for q in parts] + [npol])
    events = events[np.argsort(events["t"], kind="stable")]

    v_cam = traj.velocity_camera_m_s(np.array([traj.t_us[len(traj.t_us) // 2]]))[0]
    metadata = RecordingMetadata(
        width_px=cam.width_px,
        height_px=cam.height_px,
        camera=cam,
        sweep=SweepInfo(tuple(float(c) for c in v_cam), config.standoff_mm),  # type: ignore[arg-type]
        sensor="countersink simulator (DVXplorer model)",
        extra={
            "workpiece_id": config.workpiece.workpiece_id,
            "seed": config.seed,
            "speed_m_s": config.speed_m_s,
            "roi_rows": [r0, r1],
            "dvs": asdict(p),
            **({"epoch_us": int(config.epoch_us)} if config.epoch_us else {}),
        },
    )
    gt = ground_truth(true_holes, traj, cam, config)
    gt.update(panel_truth)
    return SweepResult(events, metadata, gt, traj, true_holes, (r0, r1), len(times), scene)


def _run_kernel(
    t_chunk,
    pos,
    rmats,
    rays,
    r0,
    cam,
    scene: SceneArrays,
    thr_on,
    thr_off,
    state,
    p,
    cap,
    out_t,
    out_x,
    out_y,
    out_p,
    out_n,
) -> None:
    events_kernel(
        t_chunk,
        pos,
        rmats,
        rays,
        r0,
        cam.focal_px,
        scene.holes,
        scene.grid,
        scene.grid_origin_mm,
        scene.grid_cell_mm,
        scene.texture,
        scene.texel_mm,
        scene.params,
        scene.lights_cam_mm,
        thr_on,
        thr_off,
        state["ref"],
        state["lp"],
        state["lp_prev_t"],
        state["blocked"],
        state["started"],
        p.dark_level,
        p.cutoff_hz,
        p.refractory_s,
        p.leak_rate_hz,
        cap,
        out_t,
        out_x,
        out_y,
        out_p,
        out_n,
    )


def project_panel_points(traj: Trajectory, cam: CameraIntrinsics, t_us: np.ndarray, points_mm: np.ndarray):
    """Pixel coordinates (len(t), len(points), 2) and depths (mm) of panel points seen at times t_us."""
    pos, rmat = traj.poses_at(t_us)
    rel = points_mm[None, :, :] - pos[:, None, :]
    cam_pts = np.einsum("tji,tpj->tpi", rmat, rel)  # R^T (p - c)
    uv = cam.project(cam_pts.reshape(-1, 3)).reshape(len(t_us), len(points_mm), 2)
    return uv, cam_pts[..., 2]


def ground_truth(true_holes: list[TrueHole], traj: Trajectory, cam: CameraIntrinsics, config: SweepConfig) -> dict:
    """Per hole: ID, true radii (mm and px), centre (px) when nearest the principal point, depth, windows.

    Pixel radii are those of the two edges seen along the optical axis: R at the surface depth Z,
    r at Z + Z' (the inner edge is deeper, so it looks smaller than r F / Z). Times are those of the
    recording: trajectory time plus ``config.epoch_us``.
    """
    ep = int(config.epoch_us)
    t_grid = np.arange(traj.t_us[0], traj.t_us[-1] + 1, 100, dtype=np.int64)
    centres = np.array([[h.x_mm, h.y_mm, 0.0] for h in true_holes]).reshape(-1, 3)
    uv, depth = project_panel_points(traj, cam, t_grid, centres)
    pp = np.array([cam.cx_px, cam.cy_px])
    holes = []
    for i, th in enumerate(true_holes):
        d = np.linalg.norm(uv[:, i, :] - pp, axis=1)
        k = int(np.argmin(d))
        lo, hi = t_grid[max(k - 1, 0)], t_grid[min(k + 1, len(t_grid) - 1)]
        t_fine = np.arange(lo, hi + 1, 1, dtype=np.int64)
        uvf, zf = project_panel_points(traj, cam, t_fine, centres[i : i + 1])
        kf = int(np.argmin(np.linalg.norm(uvf[:, 0, :] - pp, axis=1)))
        z_mm = float(zf[kf, 0])
        big_r_px = th.outer_radius_mm * cam.focal_px / z_mm
        r_px = th.inner_radius_mm * cam.focal_px / (z_mm + th.depth_mm)
        inside = (
            (uv[:, i, 0] - big_r_px >= 0)
            & (uv[:, i, 0] + big_r_px <= cam.width_px - 1)
            & (uv[:, i, 1] - big_r_px >= 0)
            & (uv[:, i, 1] + big_r_px <= cam.height_px - 1)
        )
        covers_pp = d <= big_r_px
        holes.append(
            {
                "hole_id": th.hole.hole_id,
                "countersunk": th.hole.is_countersunk,
                "x_mm": th.x_mm,
                "y_mm": th.y_mm,
                "inner_radius_mm": th.inner_radius_mm,
                "outer_radius_mm": th.outer_radius_mm,
                "angle_deg": th.angle_deg,
                "depth_mm": th.depth_mm,
                "nominal_depth_mm": th.hole.depth_mm,
                "inner_radius_px": r_px,
                "outer_radius_px": big_r_px,
                "t_center_us": int(t_fine[kf]) + ep,
                "center_px": [float(uvf[kf, 0, 0]), float(uvf[kf, 0, 1])],
                "standoff_at_center_mm": z_mm,
                "t_in_view_us": _window(t_grid, inside, k, ep),
                "t_covers_principal_point_us": _window(t_grid, covers_pp, k, ep),
            }
        )
    for th, (tilt, az), h in zip(true_holes, config.tilts_for(true_holes), holes, strict=True):
        if tilt > 0.0 and th.outer_radius_mm > th.inner_radius_mm:  # listed only where set: other truths unchanged
            h["axis_tilt_deg"], h["axis_tilt_azimuth_deg"] = tilt, az
    order = sorted(range(len(holes)), key=lambda j: holes[j]["t_center_us"])
    for n, j in enumerate(order):
        holes[j]["sweep_order"] = n
    return {
        "workpiece_id": config.workpiece.workpiece_id,
        "seed": config.seed,
        **({"part_seed": config.part_seed} if config.part_seed is not None else {}),
        **({"epoch_us": ep} if ep else {}),
        "speed_m_s": config.speed_m_s,
        "standoff_mm": config.standoff_mm,
        "camera": cam.to_dict(),
        "holes": [holes[j] for j in order],
    }


def _window(t_grid: np.ndarray, mask: np.ndarray, k: int, offset_us: int = 0) -> list[int] | None:
    """The contiguous run of ``mask`` around index k, as [t_first, t_last] + offset (None if mask[k] is False)."""
    if not mask[k]:
        return None
    lo = k
    while lo > 0 and mask[lo - 1]:
        lo -= 1
    hi = k
    while hi < len(mask) - 1 and mask[hi + 1]:
        hi += 1
    return [int(t_grid[lo]) + offset_us, int(t_grid[hi]) + offset_us]
