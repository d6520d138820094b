"""Optical flow of a static scene seen by a moving camera (the paper's image Jacobian, eq. ``jac``).

Conventions
-----------
* Image coordinates ``u_px, v_px`` are measured **from the principal point** (``u = x - cx``,
  ``v = y - cy``), in pixels, x to the right and y down, like the camera frame (X right, Y down,
  Z along the optical axis).
* The camera twist ``[vx, vy, vz, wx, wy, wz]`` is the camera's own velocity expressed in the camera
  frame: linear part in **mm/s**, angular part in **rad/s** (paper's :math:`\\vec V_N`).
* ``depth_mm`` is the depth Z of the observed point along the optical axis (for a fronto-parallel
  panel: the standoff).

For a static point the interaction matrix (Chaumette & Hutchinson; the paper's :math:`\\mathbf J`) is

.. math::

    \\begin{bmatrix}\\dot u\\\\ \\dot v\\end{bmatrix} =
    \\begin{bmatrix}
    -F/Z & 0 & u/Z & uv/F & -(F + u^2/F) & v \\\\
    0 & -F/Z & v/Z & F + v^2/F & -uv/F & -u
    \\end{bmatrix} \\vec V_N

so a camera moving towards +x makes the scene move towards -u (``u_dot = -F vx / Z``), and the planar
linear sweep of the paper reduces to ``u_dot = -F vx / Z``, ``v_dot = -F vy / Z``.
"""

from __future__ import annotations

import numpy as np

MM_PER_M = 1000.0


def image_jacobian(u_px, v_px, focal_px: float, depth_mm) -> np.ndarray:
    """Interaction matrix of image points, shape ``(..., 2, 6)``.

    Parameters
    ----------
    u_px, v_px : float or array_like
        Point coordinates relative to the principal point, pixels (broadcast together).
    focal_px : float
        Focal length F in pixels.
    depth_mm : float or array_like
        Depth Z of the point(s) in mm (broadcast with ``u_px``).

    Returns
    -------
    numpy.ndarray
        ``J`` with ``J @ twist_camera`` = ``(u_dot, v_dot)`` in px/s for a twist in (mm/s, rad/s).
        A scalar input gives shape ``(2, 6)``.
    """
    u, v, z = np.broadcast_arrays(
        np.asarray(u_px, dtype=float), np.asarray(v_px, dtype=float), np.asarray(depth_mm, dtype=float)
    )
    f = float(focal_px)
    jac = np.zeros(u.shape + (2, 6))
    jac[..., 0, 0] = -f / z
    jac[..., 0, 2] = u / z
    jac[..., 0, 3] = u * v / f
    jac[..., 0, 4] = -(f + u * u / f)
    jac[..., 0, 5] = v
    jac[..., 1, 1] = -f / z
    jac[..., 1, 2] = v / z
    jac[..., 1, 3] = f + v * v / f
    jac[..., 1, 4] = -u * v / f
    jac[..., 1, 5] = -u
    return jac


def flow_from_twist(twist_camera, u_px, v_px, focal_px: float, depth_mm) -> tuple[np.ndarray, np.ndarray]:
    """Image velocity of static points under a camera twist.

    Parameters
    ----------
    twist_camera : array_like, shape (6,)
        ``[vx, vy, vz]`` in mm/s and ``[wx, wy, wz]`` in rad/s, camera frame.
    u_px, v_px : float or array_like
        Coordinates relative to the principal point, pixels.
    focal_px : float
        Focal length F in pixels.
    depth_mm : float or array_like
        Depth of each point in mm.

    Returns
    -------
    (u_dot_px_s, v_dot_px_s) : tuple of numpy.ndarray
        Flow in px/s, broadcast shape of the inputs (0-d arrays for scalar inputs).
    """
    vx, vy, vz, wx, wy, wz = (float(c) for c in np.asarray(twist_camera, dtype=float).reshape(6))
    u, v, z = np.broadcast_arrays(
        np.asarray(u_px, dtype=float), np.asarray(v_px, dtype=float), np.asarray(depth_mm, dtype=float)
    )
    f = float(focal_px)
    u_dot = -f * vx / z + u * vz / z + (u * v / f) * wx - (f + u * u / f) * wy + v * wz
    v_dot = -f * vy / z + v * vz / z + (f + v * v / f) * wx - (u * v / f) * wy - u * wz
    return u_dot, v_dot


def planar_flow_px_s(velocity_mm_s, focal_px: float, standoff_mm: float) -> np.ndarray:
    """Flow of the paper's planar linear sweep: ``(-F vx / Z, -F vy / Z)`` in px/s.

    Parameters
    ----------
    velocity_mm_s : array_like, shape (2,) or (3,)
        Camera velocity in its own frame, mm/s (a z component is ignored: it only scales the image
        about the principal point and is not part of the paper's planar model).
    focal_px : float
        Focal length in pixels.
    standoff_mm : float
        Distance from the camera centre to the (fronto-parallel) panel, mm.
    """
    vel = np.asarray(velocity_mm_s, dtype=float).reshape(-1)
    return np.array([-focal_px * vel[0] / standoff_mm, -focal_px * vel[1] / standoff_mm])


def event_flow_px_s(
    events: np.ndarray, twist_camera, *, cx_px: float, cy_px: float, focal_px: float, depth_mm
) -> np.ndarray:
    """Per-event flow ``(N, 2)`` in px/s from the full Jacobian, for :func:`countersink.warping.warp_events`.

    Parameters
    ----------
    events : numpy.ndarray
        Batch of dtype :data:`countersink.events.EVENT_DTYPE`.
    twist_camera : array_like, shape (6,)
        Camera twist, (mm/s, rad/s), camera frame.
    cx_px, cy_px : float
        Principal point, pixels.
    focal_px : float
        Focal length, pixels.
    depth_mm : float or array_like
        Scene depth in mm: a scalar (planar scene) or one value per event.
    """
    u = events["x"].astype(np.float64) - cx_px
    v = events["y"].astype(np.float64) - cy_px
    u_dot, v_dot = flow_from_twist(twist_camera, u, v, focal_px, depth_mm)
    return np.column_stack([u_dot, v_dot])
