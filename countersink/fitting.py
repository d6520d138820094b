"""Robust concentric-circle fit of a countersink (the paper's Algorithm 1).

Model
-----
A countersink seen along its axis is two concentric circles: the inner edge (radius ``r``, where
the cone meets the bore) and the outer edge (radius ``R``, where it meets the panel), with common
centre ``(h, k)``; parameters ``Gamma = [r, R, h, k]`` in px.

Algorithm
---------
1. Initialise (unless ``init`` is given): centre = centroid of the points; ``r0``, ``R0`` = the two
   means of a 1-D 2-means clustering of the radial distances to the centroid.
2. Levenberg-Marquardt iterations. At **every** evaluation of the objective each point is associated
   with the nearer edge (hard association, paper eq. ``radial_clust``: inner iff ``d <= (r+R)/2``),
   then residuals are formed

   * ``residual="algebraic"`` (paper): ``e = (X-h)^2 + (Y-k)^2 - rho^2`` (px^2), ``rho`` = r or R;
   * ``residual="geometric"``: ``e = sqrt((X-h)^2 + (Y-k)^2) - rho`` (px), the distance to the
     circle: unbiased, equally weighted for both edges and better conditioned. Default.

   and the robust cost ``sum rho_loss(e)`` is minimised with ``loss`` = ``"huber"`` (paper),
   ``"ols"`` or ``"tukey"`` (redescending biweight).

Robust LM ("honest" Huber LM)
-----------------------------
:func:`scipy.optimize.least_squares` with ``method="lm"`` accepts no robust loss, so the LM loop is
our own (4x4 normal equations in numpy). Each iteration uses the IRLS weights ``w = psi(e)/e`` of the
loss: the gradient ``J^T W e = sum psi(e_i) grad e_i`` is the exact gradient of the robust cost, and
``J^T W J`` is a positive semi-definite Gauss-Newton approximation of its Hessian. The step solves
``(J^T W J + lambda diag(J^T W J)) step = -J^T W e`` and is accepted only if the robust cost (with the
association re-done at the new parameters) decreases; otherwise ``lambda`` grows tenfold. So this is
a descent method on the actual robust objective, not a reweighted OLS that merely hopes to converge.

Huber threshold
---------------
The paper's Huber loss switches at ``|e| = 1``. With algebraic residuals in px^2 that is far below
the noise: ``e ~ 2 rho * delta_r`` (e.g. 2 * 40 px * 0.3 px = 24 px^2), so "Huber with delta 1" is
in effect an L1 fit there. Threshold choices here:

* ``delta="mad"`` (default for Huber and Tukey): ``delta = c * sigma``, with ``sigma`` a robust
  scale of the residuals of each edge separately (``1.4826 MAD`` refined by a trimmed RMS, see
  :func:`_robust_sigma`) (so algebraic residuals of the two edges, whose scales
  differ by ``R/r``, each get their own threshold) and the usual 95 %-efficiency constants
  ``c = 1.345`` (Huber) / ``4.685`` (Tukey). Scale and fit alternate (at most ``max_scale_rounds``)
  until the scale changes by less than 2 %; within one LM run the scale is fixed, so the objective is
  well-defined.
* a float: a fixed threshold in residual units (px for geometric, px^2 for algebraic); the paper's
  literal choice is ``residual="algebraic", delta=1.0``.

Tukey is redescending and non-convex, so it starts from the Huber solution.

Which loss
----------
Huber bounds the influence of an outlier but does not remove it: a one-sided cluster of ``n_b``
outliers (a reflection on the cone wall, events seen through the bore) pulls an edge of ``n_e``
inlier points by about ``delta * n_b / n_e``. On the synthetic case of the tests (20 % outliers, a
third of them a reflection blob) Huber stays within 0.05 px on ``r`` and ``R`` and about 0.1 px on
the centre, OLS is off by up to 0.8 px, Tukey by < 0.05 px everywhere. Tukey needs the robust scale
to be meaningful, i.e. most points of each edge on the edge.

:func:`fit_circle` fits a single circle (pilot holes) with the same machinery.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Loss = Literal["huber", "ols", "tukey"]
Residual = Literal["algebraic", "geometric"]

HUBER_C = 1.345
TUKEY_C = 4.685
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class ConcentricFit:
    """Result of :func:`fit_concentric_circles`.

    Attributes
    ----------
    r_px, R_px : float
        Inner and outer radius, px.
    h_px, k_px : float
        Common centre ``(x, y)``, px.
    iterations : int
        LM iterations (Jacobian evaluations), all scale rounds together.
    converged : bool
        The last LM run met the step tolerance (or could not decrease the cost further).
    residual_rms_px : float
        RMS geometric distance of the inliers to their circle, px.
    inlier_ratio : float
        Fraction of points within ``inlier_px`` of their circle.
    n_inner, n_outer : int
        Points associated with each edge at the solution.
    edge_coverage_inner, edge_coverage_outer : float
        Fraction of the ``n_angular_bins`` angular sectors holding at least one inlier of that edge
        (an edge parallel to a sweep yields few events and shows up here).
    param_std_px : (float, float, float, float)
        Standard errors of ``(r, R, h, k)`` from the M-estimator sandwich covariance, px.
    delta : (float, float)
        Loss threshold used for the inner and outer edge, residual units (nan for OLS).
    loss, residual : str
        Settings used.
    cost : float
        Final robust cost.
    """

    r_px: float
    R_px: float
    h_px: float
    k_px: float
    iterations: int
    converged: bool
    residual_rms_px: float
    inlier_ratio: float
    n_inner: int
    n_outer: int
    edge_coverage_inner: float
    edge_coverage_outer: float
    param_std_px: tuple[float, float, float, float]
    delta: tuple[float, float]
    loss: str
    residual: str
    cost: float

    @property
    def edge_coverage(self) -> tuple[float, float]:
        return (self.edge_coverage_inner, self.edge_coverage_outer)

    @property
    def params(self) -> np.ndarray:
        """``[r, R, h, k]`` in px."""
        return np.array([self.r_px, self.R_px, self.h_px, self.k_px])


# ---------------------------------------------------------------------------------------------
# losses: rho (cost), weight psi(e)/e (IRLS), psi'(e) (for the covariance)


def _rho(e: np.ndarray, delta: np.ndarray, loss: str) -> np.ndarray:
    if loss == "ols":
        return 0.5 * e * e
    a = np.abs(e)
    if loss == "huber":
        return np.where(a <= delta, 0.5 * e * e, delta * a - 0.5 * delta * delta)
    u2 = np.minimum((e / delta) ** 2, 1.0)
    return (delta * delta / 6.0) * (1.0 - (1.0 - u2) ** 3)


def _weight(e: np.ndarray, delta: np.ndarray, loss: str) -> np.ndarray:
    if loss == "ols":
        return np.ones_like(e)
    a = np.abs(e)
    if loss == "huber":
        return np.where(a <= delta, 1.0, delta / np.maximum(a, 1e-300))
    u2 = (e / delta) ** 2
    return np.where(u2 < 1.0, (1.0 - u2) ** 2, 0.0)


def _dpsi(e: np.ndarray, delta: np.ndarray, loss: str) -> np.ndarray:
    if loss == "ols":
        return np.ones_like(e)
    if loss == "huber":
        return (np.abs(e) <= delta).astype(np.float64)
    u2 = (e / delta) ** 2
    return np.where(u2 < 1.0, (1.0 - u2) * (1.0 - 5.0 * u2), 0.0)


# ---------------------------------------------------------------------------------------------


def _evaluate(params: np.ndarray, x: np.ndarray, y: np.ndarray, residual: str, single: bool = False):
    """Association, residuals and Jacobian (N, 4) at ``params`` (``single``: every point on R)."""
    r, big_r, h, k = params
    dx = x - h
    dy = y - k
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    inner = np.zeros(x.shape[0], bool) if single else d <= 0.5 * (r + big_r)
    rho = np.where(inner, r, big_r)
    jac = np.empty((x.shape[0], 4))
    if residual == "geometric":
        e = d - rho
        inv = 1.0 / np.maximum(d, 1e-12)
        jac[:, 0] = np.where(inner, -1.0, 0.0)
        jac[:, 1] = np.where(inner, 0.0, -1.0)
        jac[:, 2] = -dx * inv
        jac[:, 3] = -dy * inv
    else:
        e = d2 - rho * rho
        jac[:, 0] = np.where(inner, -2.0 * r, 0.0)
        jac[:, 1] = np.where(inner, 0.0, -2.0 * big_r)
        jac[:, 2] = -2.0 * dx
        jac[:, 3] = -2.0 * dy
    return e, jac, inner, d


def _lm(
    params: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    residual: str,
    loss: str,
    delta_in: float,
    delta_out: float,
    max_iter: int,
    tol_px: float,
    single: bool = False,
) -> tuple[np.ndarray, int, bool, float]:
    """Robust LM with IRLS weights; returns params, iterations, converged, cost."""

    def cost_of(p):
        e, jac, inner, _ = _evaluate(p, x, y, residual, single)
        delta = np.where(inner, delta_in, delta_out)
        return float(_rho(e, delta, loss).sum()), e, jac, delta

    cost, e, jac, delta = cost_of(params)
    lam = 1e-3
    converged = False
    it = 0
    while it < max_iter:
        it += 1
        w = _weight(e, delta, loss)
        jw = jac * w[:, None]
        a = jw.T @ jac
        g = jw.T @ e
        diag = np.diag(a).copy()
        diag = np.maximum(diag, 1e-12 * max(diag.max(), 1e-300))
        accepted = False
        while lam <= 1e12:
            try:
                step = np.linalg.solve(a + lam * np.diag(diag), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            cand = params + step
            if cand[0] > 0.0 and cand[1] > 0.0 and np.all(np.isfinite(cand)):
                c_cost, c_e, c_jac, c_delta = cost_of(cand)
                if c_cost <= cost:
                    accepted = True
                    break
            lam *= 10.0
        if not accepted:
            converged = True  # no descent direction left at machine precision
            break
        params, cost, e, jac, delta = cand, c_cost, c_e, c_jac, c_delta
        lam = max(lam * 0.1, 1e-12)
        if np.max(np.abs(step)) < tol_px:
            converged = True
            break
    return params, it, converged, cost


def _kmeans_1d(d: np.ndarray, n_iter: int = 20) -> tuple[float, float]:
    lo, hi = np.percentile(d, [25.0, 75.0])
    for _ in range(n_iter):
        mid = 0.5 * (lo + hi)
        a, b = d[d <= mid], d[d > mid]
        if a.size == 0 or b.size == 0:
            break
        new_lo, new_hi = float(a.mean()), float(b.mean())
        if new_lo == lo and new_hi == hi:
            break
        lo, hi = new_lo, new_hi
    return float(lo), float(hi)


def initial_guess(points_px) -> np.ndarray:
    """Algorithm 1's initial condition ``[r0, R0, h0, k0]``: centroid and 2-means of radial distances."""
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    h, k = pts.mean(axis=0)
    d = np.hypot(pts[:, 0] - h, pts[:, 1] - k)
    r0, big_r0 = _kmeans_1d(d)
    if not big_r0 > r0:
        big_r0 = r0 + 1.0
    return np.array([max(r0, 1e-3), big_r0, h, k])


def _robust_sigma(e: np.ndarray, floor: float) -> float:
    """Robust scale of one edge's residuals.

    Starts from ``1.4826 MAD`` and refines it by the RMS of the residuals within ``+-2.5 sigma``,
    divided by 0.9546 (the standard deviation of a unit normal truncated at +-2.5), a few times.
    Plain MAD is inflated by the outliers lying near an edge (uniform noise, reflections); the
    trimmed refinement converges to the inlier noise level.
    """
    med = float(np.median(e))
    s = max(MAD_TO_SIGMA * float(np.median(np.abs(e - med))), floor)
    for _ in range(5):
        t = e[np.abs(e - med) <= 2.5 * s]
        if t.size < 3:
            break
        med = float(np.median(t))
        new = max(float(np.sqrt(np.mean((t - med) ** 2))) / 0.9546, floor)
        if abs(new - s) <= 1e-3 * s:
            s = new
            break
        s = new
    return s


def _edge_sigma(e: np.ndarray, inner: np.ndarray, floor: float) -> tuple[float, float]:
    out = [_robust_sigma(e[sel], floor) if sel.sum() >= 3 else np.nan for sel in (inner, ~inner)]
    si, so = out
    if np.isnan(si):
        si = so
    if np.isnan(so):
        so = si
    if np.isnan(si):
        si = so = floor
    return float(si), float(so)


def _coverage(ang: np.ndarray, n_bins: int) -> float:
    if ang.size == 0:
        return 0.0
    b = np.floor((ang + np.pi) / (2.0 * np.pi) * n_bins).astype(np.int64) % n_bins
    return float(np.unique(b).size) / n_bins


def _fit(
    pts: np.ndarray,
    params: np.ndarray,
    *,
    single: bool,
    loss: str,
    residual: str,
    delta: float | str,
    max_iter: int,
    tol_px: float,
    max_scale_rounds: int,
):
    """Shared driver: scale rounds and loss stages around :func:`_lm`."""
    if loss not in ("huber", "ols", "tukey"):
        raise ValueError(f"loss must be 'huber', 'ols' or 'tukey', got {loss!r}")
    if residual not in ("geometric", "algebraic"):
        raise ValueError(f"residual must be 'geometric' or 'algebraic', got {residual!r}")
    x = np.ascontiguousarray(pts[:, 0])
    y = np.ascontiguousarray(pts[:, 1])
    # Scale floor: 0.01 px of geometric distance (times 2 rho for algebraic residuals).
    floor = 0.01 if residual == "geometric" else 0.02 * max(params[0], 1.0)
    total_it = 0
    if loss == "ols":
        d_in = d_out = np.nan
        params, total_it, converged, cost = _lm(params, x, y, residual, "ols", 1.0, 1.0, max_iter, tol_px, single)
        return params, total_it, converged, cost, d_in, d_out, x, y
    for stage in ["huber"] if loss == "huber" else ["huber", "tukey"]:
        c = HUBER_C if stage == "huber" else TUKEY_C
        if delta == "mad":
            rounds = max_scale_rounds
            e, _, inner, _ = _evaluate(params, x, y, residual, single)
            s_in, s_out = _edge_sigma(e, inner, floor)
        else:
            rounds = 1
            s_in = s_out = float(delta) / c
        for _ in range(rounds):
            d_in, d_out = c * s_in, c * s_out
            params, n_it, converged, cost = _lm(params, x, y, residual, stage, d_in, d_out, max_iter, tol_px, single)
            total_it += n_it
            if delta != "mad":
                break
            e, _, inner, _ = _evaluate(params, x, y, residual, single)
            n_in, n_out = _edge_sigma(e, inner, floor)
            change = max(abs(n_in - s_in) / s_in, abs(n_out - s_out) / s_out)
            s_in, s_out = n_in, n_out
            if change < 0.02:
                break
    return params, total_it, converged, cost, d_in, d_out, x, y


def _sandwich_std(e, jac, delta_vec, loss, cols) -> tuple[float, ...]:
    """Standard errors from the M-estimator sandwich ``A^-1 B A^-1`` over the given parameter columns.

    ``A = J^T diag(psi') J``, ``B = J^T diag(psi^2) J``, with a small-sample factor ``n / (n - p)``.
    """
    j = jac[:, cols]
    psi = _weight(e, delta_vec, loss) * e
    a = j.T @ (j * _dpsi(e, delta_vec, loss)[:, None])
    b = j.T @ (j * (psi * psi)[:, None])
    n, p = j.shape
    try:
        a_inv = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return (float("nan"),) * p
    cov = a_inv @ b @ a_inv * (n / max(n - p, 1))
    return tuple(float(v) for v in np.sqrt(np.clip(np.diag(cov), 0.0, None)))


def fit_concentric_circles(
    points_px,
    *,
    loss: Loss = "huber",
    residual: Residual = "geometric",
    delta: float | Literal["mad"] = "mad",
    init=None,
    max_iter: int = 100,
    tol_px: float = 1e-5,
    max_scale_rounds: int = 5,
    inlier_px: float = 1.0,
    n_angular_bins: int = 36,
) -> ConcentricFit:
    """Fit two concentric circles to the (warped event) points of one countersink.

    Parameters
    ----------
    points_px : array_like, shape (N, 2)
        ``(x, y)`` in px: sub-pixel warped event coordinates or active pixels of one cluster.
    loss : {"huber", "ols", "tukey"}
        Robust loss (paper: Huber).
    residual : {"geometric", "algebraic"}
        Distance to the circle (px, default) or the paper's algebraic residual (px^2).
    delta : float or "mad"
        Loss threshold: fixed, in residual units, or ``"mad"`` = ``c *`` robust sigma per edge (see
        module docstring). Ignored for OLS.
    init : array_like, optional
        ``[r0, R0, h0, k0]``; default :func:`initial_guess`.
    max_iter : int
        LM iterations per run.
    tol_px : float
        Convergence: largest parameter step below this (px).
    max_scale_rounds : int
        Alternations of scale estimation and fit for ``delta="mad"``.
    inlier_px : float
        Geometric distance defining inliers for the quality figures.
    n_angular_bins : int
        Angular sectors for ``edge_coverage``.

    Returns
    -------
    ConcentricFit

    Raises
    ------
    ValueError
        Fewer than 4 points, or an unknown option.
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] < 4:
        raise ValueError(f"need at least 4 points for a concentric circle fit, got {pts.shape[0]}")
    params = initial_guess(pts) if init is None else np.asarray(init, dtype=np.float64).copy()
    params, total_it, converged, cost, d_in, d_out, x, y = _fit(
        pts,
        params,
        single=False,
        loss=loss,
        residual=residual,
        delta=delta,
        max_iter=max_iter,
        tol_px=tol_px,
        max_scale_rounds=max_scale_rounds,
    )
    if params[0] > params[1]:  # keep r < R (the association is symmetric in the two radii)
        params[[0, 1]] = params[[1, 0]]
        d_in, d_out = d_out, d_in
    r, big_r, h, k = (float(v) for v in params)

    e, jac, inner, d = _evaluate(params, x, y, residual)
    e_geo = d - np.where(inner, r, big_r)
    inl = np.abs(e_geo) <= inlier_px
    rms = float(np.sqrt(np.mean(e_geo[inl] ** 2))) if inl.any() else float("nan")
    ang = np.arctan2(y - k, x - h)
    delta_vec = np.where(inner, d_in, d_out) if loss != "ols" else np.ones_like(e)
    std = _sandwich_std(e, jac, delta_vec, loss, [0, 1, 2, 3])
    return ConcentricFit(
        r_px=r,
        R_px=big_r,
        h_px=h,
        k_px=k,
        iterations=int(total_it),
        converged=bool(converged),
        residual_rms_px=rms,
        inlier_ratio=float(inl.mean()),
        n_inner=int(inner.sum()),
        n_outer=int((~inner).sum()),
        edge_coverage_inner=_coverage(ang[inner & inl], n_angular_bins),
        edge_coverage_outer=_coverage(ang[~inner & inl], n_angular_bins),
        param_std_px=std,  # type: ignore[arg-type]
        delta=(float(d_in), float(d_out)),
        loss=loss,
        residual=residual,
        cost=float(cost),
    )


@dataclass(frozen=True)
class CircleFit:
    """Result of :func:`fit_circle` (a single edge: a pilot hole, or a countersink's outer edge alone).

    Attributes mirror :class:`ConcentricFit`: ``R_px``, ``h_px``, ``k_px`` (px), ``iterations``,
    ``converged``, ``residual_rms_px``, ``inlier_ratio``, ``edge_coverage``, ``param_std_px``
    (of ``R, h, k``), ``delta``, ``loss``, ``residual``, ``cost``.
    """

    R_px: float
    h_px: float
    k_px: float
    iterations: int
    converged: bool
    residual_rms_px: float
    inlier_ratio: float
    edge_coverage: float
    param_std_px: tuple[float, float, float]
    delta: float
    loss: str
    residual: str
    cost: float


def fit_circle(
    points_px,
    *,
    loss: Loss = "huber",
    residual: Residual = "geometric",
    delta: float | Literal["mad"] = "mad",
    init=None,
    max_iter: int = 100,
    tol_px: float = 1e-5,
    max_scale_rounds: int = 5,
    inlier_px: float = 1.0,
    n_angular_bins: int = 36,
) -> CircleFit:
    """Robust single-circle fit (the paper fits pilot holes with one circle), same machinery and options.

    ``init`` is ``[R0, h0, k0]``; by default the centroid and the median distance to it.
    """
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] < 3:
        raise ValueError(f"need at least 3 points for a circle fit, got {pts.shape[0]}")
    if init is None:
        h0, k0 = pts.mean(axis=0)
        big_r0 = float(np.median(np.hypot(pts[:, 0] - h0, pts[:, 1] - k0)))
    else:
        big_r0, h0, k0 = (float(v) for v in init)
    params = np.array([max(big_r0, 1e-3), max(big_r0, 1e-3), h0, k0])
    params, total_it, converged, cost, _, d_out, x, y = _fit(
        pts,
        params,
        single=True,
        loss=loss,
        residual=residual,
        delta=delta,
        max_iter=max_iter,
        tol_px=tol_px,
        max_scale_rounds=max_scale_rounds,
    )
    _, big_r, h, k = (float(v) for v in params)
    e, jac, _, d = _evaluate(params, x, y, residual, True)
    e_geo = d - big_r
    inl = np.abs(e_geo) <= inlier_px
    rms = float(np.sqrt(np.mean(e_geo[inl] ** 2))) if inl.any() else float("nan")
    ang = np.arctan2(y - k, x - h)
    delta_vec = np.full_like(e, d_out) if loss != "ols" else np.ones_like(e)
    std = _sandwich_std(e, jac, delta_vec, loss, [1, 2, 3])
    return CircleFit(
        R_px=big_r,
        h_px=h,
        k_px=k,
        iterations=int(total_it),
        converged=bool(converged),
        residual_rms_px=rms,
        inlier_ratio=float(inl.mean()),
        edge_coverage=_coverage(ang[inl], n_angular_bins),
        param_std_px=std,  # type: ignore[arg-type]
        delta=float(d_out),
        loss=loss,
        residual=residual,
        cost=float(cost),
    )
