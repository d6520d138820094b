"""The detector's half of the inspection: events -> per-batch IWE clusters -> tracks -> one candidate per hole.

For one linear sweep over a panel (camera velocity known, fronto-parallel panel at a known standoff), per
batch ``E_i`` of ``N_e`` consecutive events (the paper's event-count batching):

1. flow ``(u_dot, v_dot) = (-F vx / Z, -F vy / Z)`` px/s (:func:`countersink.flow.planar_flow_px_s`);
2. count IWE ``H_i`` at ``t_i`` = the batch's first timestamp (:func:`countersink.warping.warp_pixel_counts`);
3. opening, mean-shift clusters, cluster gates (:mod:`countersink.detection`): clusters cut by the image border,
   or too big / too small to be a hole, are not reported to the tracker (their centroid is biased and their rings
   incomplete); every event is mapped back to its cluster at its *warped, sub-pixel* position and those points
   travel with the detection; fragments of one hole in one batch are merged;
4. :class:`countersink.tracking.HoleTracker` links the detections (and merges fragment tracks); when a track
   closes, its events are merged at the instant the hole crosses nearest the principal point
   (:meth:`HoleDetector._candidate`) into a :class:`HoleCandidate`, the fitter's input
   (:func:`countersink.measure.measure_candidate`).

``batch_events`` (N_e) defaults to 10 000, the value of the paper. On the simulated DVXplorer sweeps (about
5-6 Mev/s at 0.5 m/s) one batch spans ~2 ms, ~10 px of image motion. Everything is deterministic numpy; ground
truth is never used here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from countersink.camera import CameraIntrinsics
from countersink.config import InspectionConfig
from countersink.detection import assign_events, detect_and_assign_sparse, detect_holes, label_image
from countersink.events import EVENT_DTYPE
from countersink.flow import MM_PER_M, planar_flow_px_s
from countersink.tracking import Detection as _Detection
from countersink.tracking import HoleReport, HoleTracker
from countersink.warping import image_of_warped_events, warp_events, warp_pixel_counts

US_PER_S = 1_000_000.0


@dataclass(frozen=True)
class _BatchHole:
    """Payload of a detection: the warped events of the cluster (and their timestamps, us), and the flow (px/s)
    they were warped with."""

    t_ref_us: int
    x_w: np.ndarray
    y_w: np.ndarray
    p: np.ndarray
    t_first_us: int
    t_last_us: int
    flow_px_s: np.ndarray
    t_us: np.ndarray


def _weighted_centre(dets: list[_Detection]) -> tuple[float, float]:
    w = np.array([d.n_events for d in dets], dtype=np.float64)
    return float(np.dot(w, [d.x_px for d in dets]) / w.sum()), float(np.dot(w, [d.y_px for d in dets]) / w.sum())


def _pooled_extent_px(dets: list[_Detection]) -> float:
    """90th percentile distance of the pooled payload points from the event-weighted centre, px."""
    x0, y0 = _weighted_centre(dets)
    x = np.concatenate([d.payload.x_w for d in dets]).astype(np.float64)
    y = np.concatenate([d.payload.y_w for d in dets]).astype(np.float64)
    return float(np.percentile(np.hypot(x - x0, y - y0), 90.0))


def _merge_fragments(dets: list[_Detection], min_separation_px: float, max_extent_px: float) -> list[_Detection]:
    """Merge detections of one batch that are fragments of one hole.

    Two holes resolved by a flat mean-shift kernel of bandwidth ``beta`` are at least ``2 beta`` apart
    (``InspectionConfig.bandwidth_px``), and a hole's ring lies within ``beta`` of its centre (the
    bandwidth's lower bound). Closer modes whose pooled events still fit in one hole (90th percentile
    distance from the merged centre at most ``max_extent_px`` = ``beta``) are one hole split by extra
    mass on one side (a scratch crossing the ring, the bore's OFF blob); two neighbouring holes spread
    their pooled events over about half their spacing or more, i.e. beyond ``beta``. Greedy, strongest
    detection first: each detection joins the first stronger one it passes both tests with; the merged
    centre is the event-weighted mean, the payloads are pooled (same batch, same flow).
    """
    if len(dets) < 2:
        return dets
    order = sorted(range(len(dets)), key=lambda i: (-dets[i].n_events, i))
    groups: list[list[int]] = []
    for i in order:
        for g in groups:
            j = g[0]
            if math.hypot(dets[i].x_px - dets[j].x_px, dets[i].y_px - dets[j].y_px) < min_separation_px and (
                _pooled_extent_px([dets[k] for k in (*g, i)]) <= max_extent_px
            ):
                g.append(i)
                break
        else:
            groups.append([i])
    if len(groups) == len(dets):
        return dets
    out = []
    for g in sorted(groups, key=min):  # keep the detector's order
        if len(g) == 1:
            out.append(dets[g[0]])
            continue
        ds = [dets[i] for i in g]
        x, y = _weighted_centre(ds)
        pls: list[_BatchHole] = [d.payload for d in ds]
        payload = _BatchHole(
            pls[0].t_ref_us,
            np.concatenate([pl.x_w for pl in pls]),
            np.concatenate([pl.y_w for pl in pls]),
            np.concatenate([pl.p for pl in pls]),
            min(pl.t_first_us for pl in pls),
            max(pl.t_last_us for pl in pls),
            pls[0].flow_px_s,
            np.concatenate([pl.t_us for pl in pls]),
        )
        out.append(_Detection(x, y, int(sum(d.n_events for d in ds)), payload=payload))
    return out


@dataclass(frozen=True)
class HoleCandidate:
    """One tracked hole ready to be measured: the detector's output, the fitter's input.

    Everything :func:`measure_candidate` needs travels here, so detection and fitting can run in
    different processes (the services issue sends this over the bus).

    Attributes
    ----------
    hole_number : int
        1-based, in sweep order.
    points_px : numpy.ndarray, shape (N, 2), float64
        Warped event positions of the merged best batches, at ``t_ref_us``, px.
    polarity : numpy.ndarray, shape (N,), int8
    center0_px : (float, float)
        Cluster centroid of the nearest batch (the fit's starting centre), px.
    t_ref_us, t_closest_us, n_batches, n_fit_batches, t_window_us, distance_to_principal_px, end_reason :
        As in :class:`HoleResult`.
    dt_s : numpy.ndarray, shape (N,), float32, or None
        Each point's event time minus the fit instant (``t_ref_us`` before its rounding to 1 us), s; with
        ``flow_px_s`` it lets the fitter re-warp the points
        with another flow (:mod:`countersink.standoff`: the flow scale that sharpens the edge measures the
        standoff). None where the sender did not carry it (then the standoff is not measured).
    flow_px_s : (float, float) or None
        The image flow the points were warped with (the nearest observation's), px/s.
    """

    hole_number: int
    points_px: np.ndarray
    polarity: np.ndarray
    center0_px: tuple[float, float]
    t_ref_us: int
    t_closest_us: float
    n_batches: int
    n_fit_batches: int
    t_window_us: tuple[int, int]
    distance_to_principal_px: float
    end_reason: str
    dt_s: np.ndarray | None = None
    flow_px_s: tuple[float, float] | None = None


class HoleDetector:
    """Streaming detection: push event packets with :meth:`feed`, call :meth:`finish` at the end.

    Batches the events (N_e), builds each batch's IWE, clusters, tracks holes across batches and
    returns a :class:`HoleCandidate` for each hole whose track closed.

    Parameters
    ----------
    camera : CameraIntrinsics
    velocity_camera_m_s : array_like, shape (2,) or (3,)
        Camera velocity in its own frame, m/s (z ignored).
    standoff_mm : float
        Camera centre to panel, mm.
    config : InspectionConfig, optional
    implementation : {"fast", "reference"}
        "fast" (default): with nearest voting, a positive ``iwe_threshold`` and ``clustering="fast"``, each batch
        is two compiled calls, :func:`countersink.warping.warp_pixel_counts` (warp, nearest pixel, touched-pixel
        counts) and :func:`countersink.detection.detect_and_assign_sparse` (opening, mean-shift, cluster
        statistics and gates, event labels, payloads in one buffer); other settings run the dense path with
        the compiled mean-shift. "reference": the dense numpy / OpenCV path, no compiled code (IWE image,
        :func:`~countersink.detection.detect_holes` with the numpy grid mean-shift, or scikit-learn's with
        ``clustering="sklearn"``, :func:`~countersink.detection.label_image`). Same detections, bit for bit
        (tests/test_fast_paths.py).
    """

    def __init__(
        self,
        camera: CameraIntrinsics,
        velocity_camera_m_s,
        standoff_mm: float,
        config: InspectionConfig | None = None,
        *,
        implementation: Literal["fast", "reference"] = "fast",
    ) -> None:
        if implementation not in ("fast", "reference"):
            raise ValueError(f"HoleDetector implementation must be 'fast' or 'reference', got {implementation!r}")
        self.implementation = implementation
        self.camera = camera
        self.standoff_mm = float(standoff_mm)
        if not (math.isfinite(self.standoff_mm) and self.standoff_mm > 0):
            raise ValueError(f"standoff_mm must be a positive number, got {standoff_mm}")
        self.flow_px_s = self._flow(velocity_camera_m_s)
        speed = float(np.hypot(self.flow_px_s[0], self.flow_px_s[1]))
        self.config = (config or InspectionConfig()).resolved(camera.focal_px, self.standoff_mm, speed)
        self.shape = (int(camera.height_px), int(camera.width_px))
        self.principal_point = (float(camera.cx_px), float(camera.cy_px))
        c = self.config
        self.tracker = HoleTracker(
            self.principal_point,
            gate_px=c.gate_px,
            max_missed=c.max_missed,
            image_shape=self.shape,
            fov_margin_px=0.0,
            n_best=c.fit_batches,
            min_batches=c.min_batches,
            fragment_distance_px=2.0 * c.bandwidth_px if c.merge_fragments else None,
        )
        self._pending: list[np.ndarray] = []
        self._n_pending = 0
        self._scratch: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.n_batches = 0
        self.n_events = 0
        self._finished = False
        self._closed_flow = self.flow_px_s

    def _flow(self, velocity_camera_m_s) -> np.ndarray:
        """Planar flow (px/s, shape (2,)) of a camera velocity (m/s, camera frame, z ignored)."""
        v = np.asarray(velocity_camera_m_s, dtype=np.float64).reshape(-1)
        if v.size < 2 or v.size > 3 or not np.all(np.isfinite(v)):
            raise ValueError(f"velocity_camera_m_s must be 2 or 3 finite numbers, got {v.tolist()}")
        return planar_flow_px_s(v[:2] * MM_PER_M, self.camera.focal_px, self.standoff_mm)

    def set_velocity(self, velocity_camera_m_s) -> None:
        """Use this camera velocity for the batches processed from now on (flow from the kinematics).

        A batch is processed by the :meth:`feed` call that completes it, so the velocity set before that
        call warps the whole batch. Each detection keeps the flow its batch was warped with: the tracker's
        closest-approach time and the merge of a hole's best batches use those flows.

        Parameters
        ----------
        velocity_camera_m_s : array_like, shape (2,) or (3,)
            Camera velocity in its own frame, m/s (z ignored, as in ``__init__``).
        """
        self.flow_px_s = self._flow(velocity_camera_m_s)

    def feed(self, events: np.ndarray) -> list[HoleCandidate]:
        """Add a packet of time-sorted events; process every full batch of ``batch_events``."""
        if self._finished:
            raise RuntimeError("finish() was already called")
        if events.dtype != EVENT_DTYPE:
            events = np.asarray(events).astype(EVENT_DTYPE)
        if events.shape[0] == 0:
            return []
        out: list[HoleCandidate] = []
        n_e = self.config.batch_events
        if self._n_pending + events.shape[0] < n_e:
            self._pending.append(events)
            self._n_pending += events.shape[0]
            return out
        # Only the batch that straddles the pending events and this packet is copied; the other full batches
        # are views of the packet (the same batches as concatenating everything first).
        s = 0
        if self._n_pending:
            s = n_e - self._n_pending
            out += self._process_batch(np.concatenate([*self._pending, events[:s]]))
        n_full = s + ((events.shape[0] - s) // n_e) * n_e
        for b in range(s, n_full, n_e):
            out += self._process_batch(events[b : b + n_e])
        rest = events[n_full:].copy()  # < batch_events events; no view that keeps the packet alive
        self._pending = [rest] if rest.shape[0] else []
        self._n_pending = rest.shape[0]
        return out

    def finish(self) -> list[HoleCandidate]:
        """Process the last partial batch (if at least half a batch) and close every track."""
        if self._finished:
            return []
        out: list[HoleCandidate] = []
        if self._n_pending >= self.config.batch_events // 2:
            out += self._process_batch(np.concatenate(self._pending))
        self._pending = []
        self._n_pending = 0
        out += [self._candidate(rep) for rep in self.tracker.finish()]
        self._finished = True
        return out

    def detect_batch(self, batch: np.ndarray) -> tuple[int, list[_Detection]]:
        """Detections of one batch (reference time, detections with warped-event payloads)."""
        c = self.config
        t_ref = int(batch["t"][0])
        flow = self.flow_px_s
        fast = self.implementation == "fast" and c.voting == "nearest" and c.iwe_threshold > 0
        if fast and c.clustering == "fast":
            dets = self._detect_batch_fused(batch, t_ref)
            return t_ref, _merge_fragments(dets, 2.0 * c.bandwidth_px, c.bandwidth_px) if c.merge_fragments else dets
        # the dense path: IWE image, opening, mean-shift, label image; the reference runs no compiled code (its
        # "fast" mean-shift is the numpy grid one), settings the fast path lacks keep the compiled mean-shift
        x_w, y_w = warp_events(batch, flow, t_ref)
        iwe = image_of_warped_events(batch, flow, t_ref, self.shape, voting=c.voting, use_polarity=False)
        method = "grid" if self.implementation == "reference" and c.clustering == "fast" else c.clustering
        clusters = detect_holes(
            iwe,
            bandwidth_px=c.bandwidth_px,
            threshold=c.iwe_threshold,
            opening_kernel_px=c.opening_kernel_px,
            min_cluster_px=c.min_cluster_px,
            method=method,
        )
        height, width = self.shape
        m = c.border_margin_px
        keep = []
        for cl in clusters:
            p = cl.points_px
            if cl.n_events < c.min_cluster_events:
                continue
            d = np.hypot(p[:, 0] - cl.centroid_px[0], p[:, 1] - cl.centroid_px[1])
            if float(np.percentile(d, 90.0)) > c.max_hole_radius_px:
                continue
            lo, hi = p.min(axis=0), p.max(axis=0)
            if lo[0] < m or lo[1] < m or hi[0] > width - 1 - m or hi[1] > height - 1 - m:
                continue
            keep.append(cl)
        if not keep:
            return t_ref, []
        lab = assign_events(x_w, y_w, label_image(keep, self.shape, dilate_px=1))
        dets = []
        t = batch["t"]
        for cl in keep:
            sel = np.flatnonzero(lab == cl.label)
            if sel.size < c.min_cluster_events:
                continue
            payload = _BatchHole(
                t_ref,
                x_w[sel].astype(np.float32),
                y_w[sel].astype(np.float32),
                batch["p"][sel].copy(),
                int(t[sel[0]]),
                int(t[sel[-1]]),
                flow,
                t[sel].copy(),
            )
            dets.append(_Detection(cl.centroid_px[0], cl.centroid_px[1], int(sel.size), payload=payload))
        return t_ref, _merge_fragments(dets, 2.0 * c.bandwidth_px, c.bandwidth_px) if c.merge_fragments else dets

    def _get_scratch(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All-zero work images (uint8, int32 labels, int32 counts) of the compiled kernels, left all-zero by them."""
        if self._scratch is None:
            n_pix = self.shape[0] * self.shape[1]
            self._scratch = (np.zeros(n_pix, np.uint8), np.zeros(n_pix, np.int32), np.zeros(n_pix, np.int32))
        return self._scratch

    def _detect_batch_fused(self, batch: np.ndarray, t_ref: int) -> list[_Detection]:
        """``detect_batch``'s default path: two compiled calls (the reference's detections and payloads bit for bit)."""
        c = self.config
        scratch = self._get_scratch()
        x_w, y_w, pix, flat, counts = warp_pixel_counts(batch, self.flow_px_s, t_ref, self.shape, scratch[2])
        bd = detect_and_assign_sparse(
            flat,
            counts,
            pix,
            x_w,
            y_w,
            batch["t"],
            batch["p"],
            self.shape,
            bandwidth_px=c.bandwidth_px,
            threshold=c.iwe_threshold,
            opening_kernel_px=c.opening_kernel_px,
            min_cluster_px=c.min_cluster_px,
            min_cluster_events=c.min_cluster_events,
            max_radius_px=c.max_hole_radius_px,
            border_margin_px=c.border_margin_px,
            dilate_px=1,
            scratch_u8=scratch[0],
            scratch_i32=scratch[1],
        )
        off = bd.offsets.tolist()
        cx, cy, n_ev = bd.cx_px.tolist(), bd.cy_px.tolist(), bd.n_events.tolist()
        t_first, t_last = bd.t_first_us.tolist(), bd.t_last_us.tolist()
        return [
            _Detection(
                cx[i],
                cy[i],
                n_ev[i],
                payload=_BatchHole(
                    t_ref,
                    bd.x_w[off[i] : off[i + 1]],
                    bd.y_w[off[i] : off[i + 1]],
                    bd.p[off[i] : off[i + 1]],
                    t_first[i],
                    t_last[i],
                    self.flow_px_s,
                    bd.t_us[off[i] : off[i + 1]],
                ),
            )
            for i in range(len(cx))
        ]

    def _process_batch(self, batch: np.ndarray) -> list[HoleCandidate]:
        t_ref, dets = self.detect_batch(batch)
        self.n_batches += 1
        self.n_events += int(batch.shape[0])
        self._closed_flow = self.flow_px_s  # the flow the tracker closes tracks with (also in finish)
        return [self._candidate(rep) for rep in self.tracker.update(t_ref, dets, self.flow_px_s)]

    def _closest_approach_us(self, rep: HoleReport, flow: np.ndarray) -> float:
        """The tracker's closest-approach time of a hole (constant flow through its nearest observation), us."""
        best = min(rep.observations, key=lambda o: o.distance_to_principal_px)
        speed2 = float(flow @ flow)
        if speed2 == 0.0:
            return float(best.t_ref_us)
        rel = np.asarray(self.principal_point, dtype=np.float64) - np.array([best.x_px, best.y_px])
        return float(best.t_ref_us + (rel @ flow) / speed2 * US_PER_S)

    def _candidate(self, rep: HoleReport) -> HoleCandidate:
        """Merge a closed track's events at the instant its centre crosses nearest the principal point.

        The crossing time ``t_c`` is the closest approach of the constant-flow line through the observation
        nearest the principal point (clamped to the observed time span: a hole cut by the end of the sweep is
        fitted where it was last seen). Every observation whose centre was within ``max_fit_distance_px`` of
        the hole's position at ``t_c`` is used: the fit window runs *along the track* about the closest
        approach (the smaller of a view-angle bound and the parallax bound,
        :func:`countersink.scales.pixel_scales`), whatever the track's lateral offset from the principal point
        (a sweep line beside the row of holes; the offset itself is bounded by the fitter,
        ``max_track_offset_px``). On a track through the principal point this is the distance from it, the
        former window. Its events are moved to ``t_c`` along the mean of its own flow and the nearest
        observation's flow times ``t_c - t_ref`` (exact for a constant acceleration, and simply that flow at a
        constant velocity). With fewer such observations than ``fit_batches`` (a fast sweep moves the image by
        a large part of the window in one batch, or the track was cut by the sweep's end) the ``fit_batches``
        nearest ones are used. More than ``max_fit_points`` merged events are thinned by a fixed stride (the
        fit's cost is bounded; its precision is set by the edge width long before that).
        """
        c = self.config
        best = rep.best
        near = best[0]
        f0 = near.payload.flow_px_s
        t_closest = float(rep.t_closest_us)
        if not np.array_equal(f0, self._closed_flow):
            t_closest = self._closest_approach_us(rep, f0)
        obs_t = [ob.t_ref_us for ob in rep.observations]
        t_fit = min(max(t_closest, float(min(obs_t))), float(max(obs_t)))
        dt0 = (t_fit - near.t_ref_us) / US_PER_S
        cx0, cy0 = near.x_px + float(f0[0]) * dt0, near.y_px + float(f0[1]) * dt0
        dist = math.hypot(cx0 - self.principal_point[0], cy0 - self.principal_point[1])
        used = [ob for ob in rep.observations if math.hypot(ob.x_px - cx0, ob.y_px - cy0) <= c.max_fit_distance_px]
        if len(used) < len(best):  # fast sweeps: a batch moves the image by a large part of the window
            used = list(best)
        xs, ys, ps, ts = [], [], [], []
        for ob in used:
            pl: _BatchHole = ob.payload
            dt = (t_fit - pl.t_ref_us) / US_PER_S
            fx, fy = 0.5 * (pl.flow_px_s[0] + f0[0]), 0.5 * (pl.flow_px_s[1] + f0[1])
            xs.append(pl.x_w.astype(np.float64) + fx * dt)
            ys.append(pl.y_w.astype(np.float64) + fy * dt)
            ps.append(pl.p)
            ts.append(pl.t_us)
        pts = np.column_stack([np.concatenate(xs), np.concatenate(ys)])
        pol = np.concatenate(ps).astype(np.int8)
        dt_s = ((np.concatenate(ts) - t_fit) / US_PER_S).astype(np.float32)
        if pts.shape[0] > c.max_fit_points:
            step = -(-pts.shape[0] // c.max_fit_points)
            pts, pol, dt_s = pts[::step], pol[::step], dt_s[::step]
        return HoleCandidate(
            hole_number=rep.hole_number,
            points_px=pts,
            polarity=pol,
            center0_px=(float(cx0), float(cy0)),
            t_ref_us=int(round(t_fit)),
            t_closest_us=t_closest,
            n_batches=int(rep.n_batches),
            n_fit_batches=len(used),
            t_window_us=(min(ob.payload.t_first_us for ob in used), max(ob.payload.t_last_us for ob in used)),
            distance_to_principal_px=float(dist),
            end_reason=str(rep.end_reason),
            dt_s=dt_s,
            flow_px_s=(float(f0[0]), float(f0[1])),
        )
