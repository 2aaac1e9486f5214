"""Independent NumPy oracle of the errorlab planner and truth model.

Written from ``docs/model.md`` alone (not from the JAX code), so that agreement between the two
shows the document is complete. Section numbers below ("§4") are those of ``docs/model.md``.

Two implementations of the same model:

* :func:`simulate_loop` -- a per-sample Python loop with scalar ``math`` and 3x3 matrices, what a
  researcher writes first;
* :func:`simulate_vectorised` -- the same model broadcast over samples with NumPy.

Both take a ``params`` dict (keys and defaults in :data:`DEFAULT_PARAMS`) and an ``(n, 34)``
array of perturbations whose columns are :data:`PERTURBATION_FIELDS` (§9, §11), and return a dict
of ``(n, T)`` per-target and ``(n,)`` per-sample arrays (see :data:`TARGET_KEYS`,
:data:`SAMPLE_KEYS`).

Readings of the document where it leaves a choice (documented where they are used):

* the truth model selects the trocar by the hard argmin of §7 (first minimum on ties); the
  softmax weights of §7 are only "a smooth alternative (for gradients)";
* Function 1 in the world (§9) uses the true radius everywhere in §4, i.e. both in
  ``D_FoV = 2 r sin(psi_view / 2)`` and in ``kappa2`` (with the nominal nodal distance);
* the believed trocar is moved once by the summed (placement + detection) ring and meridian
  distances (§9), not by two successive moves;
* "the click must lie in the image disc" (§4) is read as: the nominal click lies within
  ``D_pixel / 2`` pixels of the image centre (a ``ValueError`` otherwise);
* in polar mode ``kappa_deg`` and ``d_pixel_percent`` have no effect (§9 uses them only
  through the image).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "DEFAULT_PARAMS",
    "PERTURBATION_FIELDS",
    "SAMPLE_KEYS",
    "TARGET_KEYS",
    "kappa2_deg",
    "pixel_to_point",
    "point_to_pixel",
    "polar_to_point",
    "simulate_loop",
    "simulate_vectorised",
]

#: Columns of the perturbation array, in order (§9, §11); units in the names.
PERTURBATION_FIELDS: tuple[str, ...] = (
    "robot_alignment_z_deg",
    "instrument_offset_x_mm",
    "instrument_offset_y_mm",
    "joint_offset_theta2_deg",
    "joint_offset_theta4_deg",
    "joint_offset_depth_mm",
    "trocar_roll_deg",
    "trocar_yaw_deg",
    "trocar_placement_ring_mm",
    "trocar_placement_meridian_mm",
    "trocar_detection_ring_mm",
    "trocar_detection_meridian_mm",
    "eye_tilt_x_deg",
    "eye_tilt_y_deg",
    "eye_detection_x_deg",
    "eye_detection_y_deg",
    "kappa_deg",
    "eye_radius_mm",
    "d_pixel_percent",
    "microscope_level_x_deg",
    "microscope_level_y_deg",
    "trocar_pitch_deg",
    "eye_centre_x_mm",
    "eye_centre_y_mm",
    "eye_centre_z_mm",
    "eye_centre_detection_x_mm",
    "eye_centre_detection_y_mm",
    "eye_centre_detection_z_mm",
    "rcm_offset_axial_mm",
    "rcm_offset_ring_mm",
    "rcm_offset_meridian_mm",
    "instrument_attachment_mm",
    "target_theta_deg",
    "target_phi_deg",
)

#: Returned per-target quantities, each of shape (n, T).
TARGET_KEYS: tuple[str, ...] = (
    "theta2_deg",
    "theta4_deg",
    "depth_mm",
    "theta2_error_deg",
    "theta4_error_deg",
    "depth_error_mm",
    "tip_error_mm",
    "tip_gap_mm",
)

#: Returned per-sample quantities, each of shape (n,).
SAMPLE_KEYS: tuple[str, ...] = (
    "alpha_deg",
    "beta_deg",
    "trocar_index",
    "theta_ini_deg",
    "gamma_deg",
    "initial_position_mm",
    "visible_centre_error_mm",
    "rcm_error_mm",
)

#: Model parameters and their defaults (§4-§10). ``targets_deg`` is (T, 2) of (theta, phi).
DEFAULT_PARAMS: dict = {
    "targets_deg": np.array([[170.0, 0.0], [170.0, 90.0], [170.0, 180.0], [170.0, 270.0]]),
    "centre_deg": np.array([180.0, 0.0]),
    "radius_mm": 12.1,
    "kappa_deg": 5.0,
    "nodal_mm": 16.4,
    "d_pixel": 1000.0,
    "fov_deg": 45.0,
    "centre_x_px": 0.0,
    "centre_y_px": 0.0,
    "ring_radius_mm": 3.0 / math.sin(math.radians(20.0)),
    "offsets_deg": (-20.0, 0.0, 20.0),
    "side": 3,
    "tilt_limit_deg": 10.0,
    "theta_ini_deg": 23.0,
    "theta_ini_range_deg": 8.0,
    "visible_half_angle_deg": 20.0,
    "max_depth_mm": 30.0,
    "lever_mm": 79.1793,
    "stroke_mm": 13.5,
    "stroke_offset_mm": 0.17213,
    "grid_step_mm": 0.1,
    "initial_position": "grid",
    "instrument_length_mm": 35.0,
    "instrument_insert_mm": 20.0,
    "through_image": False,
    "compensate_kappa": True,
    # §9a belief options (defaults: errorlab 0.1's model)
    "trocar_position": "eye_pose",
    "placement_known": True,
    "rcm": "true_trocar",
    "eye_reference": "centre",
    "trocar_angles": "registration",
}


def _resolve(params: dict | None) -> dict:
    """Merge ``params`` over :data:`DEFAULT_PARAMS` and validate it."""
    params = {} if params is None else dict(params)
    unknown = set(params) - set(DEFAULT_PARAMS)
    if unknown:
        raise KeyError(f"unknown parameters: {sorted(unknown)}")
    p = {**DEFAULT_PARAMS, **params}
    p["targets_deg"] = np.atleast_2d(np.asarray(p["targets_deg"], dtype=float))
    p["centre_deg"] = np.asarray(p["centre_deg"], dtype=float).reshape(2)
    p["offsets_deg"] = tuple(float(o) for o in p["offsets_deg"])
    if p["targets_deg"].ndim != 2 or p["targets_deg"].shape[1] != 2:
        raise ValueError("targets_deg must have shape (T, 2)")
    if p["side"] not in (3, 9):
        raise ValueError("side must be 3 or 9 (o'clock)")
    if p["initial_position"] not in ("grid", "exact"):
        raise ValueError('initial_position must be "grid" or "exact"')
    options = {
        "trocar_position": ("eye_pose", "tracked"),
        "rcm": ("true_trocar", "believed_trocar"),
        "eye_reference": ("centre", "limbus"),
        "trocar_angles": ("registration", "placement"),
    }
    for key, allowed in options.items():
        if p[key] not in allowed:
            raise ValueError(f"{key} must be one of {allowed}")
    if p["trocar_position"] == "tracked" and not p["placement_known"]:
        raise ValueError("a tracked trocar sees its placement (§9a)")
    return p


def _perturbation_matrix(perturbations: np.ndarray) -> np.ndarray:
    x = np.asarray(perturbations, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != len(PERTURBATION_FIELDS):
        raise ValueError(f"perturbations must have shape (n, {len(PERTURBATION_FIELDS)})")
    return x


def _side_angles(side: int) -> tuple[float, float]:
    """(phi_side, psi_side) in radians: §5 (ring clock angle) and §2 (robot frame)."""
    if side == 3:
        return math.radians(90.0), 0.0
    return math.radians(270.0), math.pi


# ---------------------------------------------------------------------------------------------
# Public helpers (§3, §4), NumPy broadcasting.
# ---------------------------------------------------------------------------------------------


def kappa2_deg(kappa_deg, nodal_mm, radius_mm):
    """Fovea compensation angle kappa2 [deg] (§4, seed Eqs. (foveaconpensate1-2)).

    With ``t = tan(kappa)`` and ``d = l_nodal - r``::

        x = (-t^2 d + sqrt(r^2 (1 + t^2) - t^2 d^2)) / (1 + t^2),  y = t (x + d)
        kappa2 = arcsin(y / r)

    Broadcasts over its arguments; 6.77 deg for (5 deg, 16.4 mm, 12.1 mm).
    """
    t = np.tan(np.radians(kappa_deg))
    r = np.asarray(radius_mm, dtype=float)
    d = nodal_mm - r
    x = (-(t**2) * d + np.sqrt(r**2 * (1.0 + t**2) - t**2 * d**2)) / (1.0 + t**2)
    y = t * (x + d)
    return np.degrees(np.arcsin(y / r))


def polar_to_point(theta_deg, phi_deg, radius_mm):
    """Retinal point of polar coordinates (§3), shape ``broadcast(...) + (3,)``.

    ``p(theta, phi; r) = r (-sin(theta) cos(phi), sin(theta) sin(phi), cos(theta))`` with theta
    from the anterior pole and phi the clock angle from 12 o'clock (-X), clockwise (D4).
    """
    th = np.radians(theta_deg)
    ph = np.radians(phi_deg)
    r = np.asarray(radius_mm, dtype=float)
    th, ph, r = np.broadcast_arrays(th, ph, r)
    return np.stack(
        [-r * np.sin(th) * np.cos(ph), r * np.sin(th) * np.sin(ph), r * np.cos(th)], axis=-1
    )


def _mm_per_pixel(radius_mm, d_pixel, fov_deg):
    """``k = D_FoV / D_pixel`` with ``D_FoV = 2 r sin(psi_view / 2)`` (§4, Eq. (conversion))."""
    return 2.0 * np.asarray(radius_mm, dtype=float) * np.sin(np.radians(fov_deg) / 2.0) / d_pixel


def pixel_to_point(
    pixel,
    radius_mm,
    d_pixel,
    fov_deg,
    centre_x_px=0.0,
    centre_y_px=0.0,
    kappa2_angle_deg=0.0,
):
    """Function 1: pixel ``(..., 2)`` as (x, y) -> body-frame retinal point ``(..., 3)`` (§4).

    ``(X, Y) = k (y - c_y, x - c_x)``, ``q = (X, Y, -sqrt(r^2 - X^2 - Y^2))`` (orthographic,
    fovea-centred), ``p = rotx(kappa2) q`` (``kappa2_angle_deg`` [deg]; 0: no compensation).
    Clicks with ``X^2 + Y^2 > r^2`` give NaN. All arguments broadcast.
    """
    pixel = np.asarray(pixel, dtype=float)
    k = _mm_per_pixel(radius_mm, d_pixel, fov_deg)
    r = np.asarray(radius_mm, dtype=float)
    big_x = k * (pixel[..., 1] - centre_y_px)
    big_y = k * (pixel[..., 0] - centre_x_px)
    qz = -np.sqrt(r**2 - big_x**2 - big_y**2)
    a = np.radians(kappa2_angle_deg)
    c, s = np.cos(a), np.sin(a)
    # rotx(a) (X, Y, qz)
    return np.stack(np.broadcast_arrays(big_x, c * big_y - s * qz, s * big_y + c * qz), axis=-1)


def point_to_pixel(
    point,
    radius_mm,
    d_pixel,
    fov_deg,
    centre_x_px=0.0,
    centre_y_px=0.0,
    kappa2_angle_deg=0.0,
):
    """Inverse of Function 1: body point ``(..., 3)`` -> pixel ``(..., 2)`` as (x, y) (§4).

    Applies ``rotx(-kappa2)`` and then ``x = c_x + Y / k``, ``y = c_y + X / k``.
    """
    point = np.asarray(point, dtype=float)
    k = _mm_per_pixel(radius_mm, d_pixel, fov_deg)
    a = np.radians(kappa2_angle_deg)
    c, s = np.cos(a), np.sin(a)
    # rotx(-a) p: only its X and Y are needed
    big_x = point[..., 0]
    big_y = c * point[..., 1] + s * point[..., 2]
    return np.stack(np.broadcast_arrays(centre_x_px + big_y / k, centre_y_px + big_x / k), axis=-1)


# ---------------------------------------------------------------------------------------------
# Loop implementation: scalar math and 3x3 matrices, one sample at a time.
# ---------------------------------------------------------------------------------------------


def _rx(a: float) -> np.ndarray:
    """rotx (§1), radians."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    """roty (§1), radians."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    """rotz (§1), radians."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot(n: np.ndarray, a: float) -> np.ndarray:
    """Rodrigues rotation about the unit vector ``n`` (§1)."""
    n = n / math.sqrt(float(n @ n))
    k = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3) + math.sin(a) * k + (1.0 - math.cos(a)) * (k @ k)


def _norm(v: np.ndarray) -> float:
    return math.sqrt(float(v @ v))


def _polar_1(theta_deg: float, phi_deg: float, r: float) -> np.ndarray:
    """§3 for one point."""
    th, ph = math.radians(theta_deg), math.radians(phi_deg)
    return np.array(
        [-r * math.sin(th) * math.cos(ph), r * math.sin(th) * math.sin(ph), r * math.cos(th)]
    )


def _kappa2_1(kappa_deg: float, nodal_mm: float, r: float) -> float:
    """§4 kappa2 [rad] for scalars."""
    t = math.tan(math.radians(kappa_deg))
    d = nodal_mm - r
    x = (-t * t * d + math.sqrt(r * r * (1.0 + t * t) - t * t * d * d)) / (1.0 + t * t)
    return math.asin(t * (x + d) / r)


def _k_1(r: float, d_pixel: float, fov_deg: float) -> float:
    """§4 mm per pixel."""
    return 2.0 * r * math.sin(math.radians(fov_deg) / 2.0) / d_pixel


def _to_pixel_1(p, r, d_pixel, fov_deg, cx, cy, kappa2):
    """§4 inverse for one point (kappa2 in rad); returns (x, y)."""
    k = _k_1(r, d_pixel, fov_deg)
    q = _rx(-kappa2) @ p
    return cx + q[1] / k, cy + q[0] / k


def _from_pixel_1(px, r, d_pixel, fov_deg, cx, cy, kappa2):
    """Function 1 (§4) for one pixel (x, y) (kappa2 in rad)."""
    k = _k_1(r, d_pixel, fov_deg)
    big_x, big_y = k * (px[1] - cy), k * (px[0] - cx)
    q = np.array([big_x, big_y, -math.sqrt(r * r - big_x * big_x - big_y * big_y)])
    return _rx(kappa2) @ q


def _tilt_1(c: np.ndarray, r: float, limit: float) -> tuple[float, float]:
    """Function 3 (§6): clipped (alpha, beta) [rad] that bring c to the view centre."""
    a_req = 0.5 * math.asin(-c[1] / r)
    b_req = 0.5 * math.asin(c[0] / (r * math.cos(2.0 * a_req)))
    return min(max(a_req, -limit), limit), min(max(b_req, -limit), limit)


def _p_fov2_1(alpha: float, beta: float, r: float) -> np.ndarray:
    """Body-frame view centre of the eye tilted by (alpha, beta) (§6, D6)."""
    return _ry(-2.0 * beta) @ _rx(-2.0 * alpha) @ np.array([0.0, 0.0, -r])


def _tangent_1(p: np.ndarray) -> np.ndarray:
    """Ring tangent ``t = (p x e_z) / |p x e_z|`` of the trocar frame (§5)."""
    t = np.cross(p, np.array([0.0, 0.0, 1.0]))
    return t / _norm(t)


def _move_1(p: np.ndarray, ring_mm: float, meridian_mm: float) -> np.ndarray:
    """Move a sclera point along the ring, then the meridian (§5)."""
    rho_p = math.hypot(p[0], p[1])
    q = _rz(-ring_mm / rho_p) @ p
    return _rot(_tangent_1(q), -meridian_mm / _norm(q)) @ q


def _joints_1(frame: np.ndarray, v: np.ndarray) -> tuple[float, float, float]:
    """Function 5 (§8): (theta2, theta4) [rad] and depth of v in the robot frame."""
    w = frame.T @ v
    k = _norm(w)
    return math.asin(-w[0] / k), math.atan2(w[1], -w[2]), k


def _centre_1(s0: float, stroke: float, lever: float, offset: float) -> float:
    """Working-angle centre of theta2 at actuator position s0 (§7)."""
    lo = math.atan((-stroke - s0 - offset) / lever)
    hi = math.atan((stroke - s0 - offset) / lever)
    return 0.5 * (lo + hi)


def _initial_position_1(gamma: float, p: dict) -> float:
    """Initial actuator position s0 [mm] (§7): brute-force grid argmin or the exact root."""
    stroke, lever, offset = p["stroke_mm"], p["lever_mm"], p["stroke_offset_mm"]
    if p["initial_position"] == "exact":
        t = math.tan(2.0 * gamma)
        big = lever * lever + stroke * stroke
        u = -t * big / (lever + math.sqrt(lever * lever + t * t * big))
        return min(max(u - offset, -stroke), stroke)
    n_grid = int(round(2.0 * stroke / p["grid_step_mm"]))
    best_s, best_d = 0.0, math.inf
    for i in range(n_grid + 1):
        s = -stroke + i * p["grid_step_mm"]
        d = abs(_centre_1(s, stroke, lever, offset) - gamma)
        if d < best_d:  # strict: the first minimum wins ties
            best_s, best_d = s, d
    return best_s


def _simulate_one(p: dict, row: np.ndarray) -> dict:
    """Plan (§5-§8) and execute (§9) one sample with scalar math."""
    e = {name: float(v) for name, v in zip(PERTURBATION_FIELDS, row, strict=True)}
    deg = math.radians
    r0 = float(p["radius_mm"])
    rw = r0 + e["eye_radius_mm"]

    # §9 belief and world of the targets and the centre
    angles = [tuple(t) for t in p["targets_deg"]] + [tuple(p["centre_deg"])]
    if not p["through_image"]:
        belief = [_polar_1(th, ph, r0) for th, ph in angles]
        world = [_polar_1(th, ph, rw) for th, ph in angles]
    else:
        img = (p["fov_deg"], p["centre_x_px"], p["centre_y_px"])
        k2_nominal = _kappa2_1(p["kappa_deg"], p["nodal_mm"], r0)
        k2_belief = k2_nominal if p["compensate_kappa"] else 0.0
        k2_world = _kappa2_1(p["kappa_deg"] + e["kappa_deg"], p["nodal_mm"], rw)
        d_pixel_belief = p["d_pixel"] * (1.0 + e["d_pixel_percent"] / 100.0)
        belief, world = [], []
        for th, ph in angles:
            click = _to_pixel_1(_polar_1(th, ph, r0), r0, p["d_pixel"], *img, k2_nominal)
            if math.hypot(click[0] - img[1], click[1] - img[2]) > p["d_pixel"] / 2.0:
                raise ValueError(f"target ({th:g}, {ph:g}) deg lies outside the fundus image")
            belief.append(_from_pixel_1(click, r0, d_pixel_belief, *img, k2_belief))
            world.append(_from_pixel_1(click, rw, p["d_pixel"], *img, k2_world))
    targets_b, centre_b = belief[:-1], belief[-1]
    targets_wb, centre_wb = world[:-1], world[-1]  # body frame of the true eye

    # §9 reconstruction error of the believed targets (not the centre)
    d_theta, d_phi = deg(e["target_theta_deg"]), deg(e["target_phi_deg"])
    moved = []
    for t_b, (_, ph) in zip(targets_b, angles[:-1], strict=True):
        axis = np.array([math.sin(deg(ph) + d_phi), math.cos(deg(ph) + d_phi), 0.0])
        moved.append(_rot(axis, -d_theta) @ _rz(-d_phi) @ t_b)
    targets_b = moved

    # §6 Function 3 on the belief; §9 world and detected tilt
    alpha, beta = _tilt_1(centre_b, r0, deg(p["tilt_limit_deg"]))
    alpha_w, beta_w = alpha + deg(e["eye_tilt_x_deg"]), beta + deg(e["eye_tilt_y_deg"])
    alpha_b = alpha_w + deg(e["eye_detection_x_deg"])
    beta_b = beta_w + deg(e["eye_detection_y_deg"])
    rot_w = _ry(beta_w) @ _rx(alpha_w)
    rot_b = _ry(beta_b) @ _rx(alpha_b)

    # §9 eye centres
    c_w = np.array([e["eye_centre_x_mm"], e["eye_centre_y_mm"], e["eye_centre_z_mm"]])
    c_b = np.array([e["eye_centre_detection_x_mm"], e["eye_centre_detection_y_mm"],
                    e["eye_centre_detection_z_mm"]])
    if p["eye_reference"] == "limbus":
        c_b = c_b + (rot_w - rot_b) @ np.array([0.0, 0.0, r0])

    # §5, §9 trocars: true body frame (placement, and the placement reading of roll/yaw);
    # believed world position from the eye pose (known placement + detection) or tracked
    phi_side, psi_side = _side_angles(p["side"])
    rho = float(p["ring_radius_mm"])
    known = 1.0 if p["placement_known"] else 0.0
    trocars_true, trocars_bw = [], []
    for off in p["offsets_deg"]:
        phi = phi_side + deg(off)
        base_b = np.array([-rho * math.cos(phi), rho * math.sin(phi), math.sqrt(r0**2 - rho**2)])
        base_w = np.array([-rho * math.cos(phi), rho * math.sin(phi), math.sqrt(rw**2 - rho**2)])
        true = _move_1(base_w, e["trocar_placement_ring_mm"], e["trocar_placement_meridian_mm"])
        if p["trocar_angles"] == "placement":
            t_ax = _tangent_1(true)
            b_ax = np.cross(true / _norm(true), t_ax)
            turn = _rot(b_ax, deg(e["trocar_yaw_deg"])) @ _rot(t_ax, deg(e["trocar_roll_deg"]))
            true = turn @ true
        trocars_true.append(true)
        if p["trocar_position"] == "tracked":
            seen = _move_1(true, e["trocar_detection_ring_mm"], e["trocar_detection_meridian_mm"])
            trocars_bw.append(c_w + rot_w @ seen)
        else:
            believed = _move_1(
                base_b,
                known * e["trocar_placement_ring_mm"] + e["trocar_detection_ring_mm"],
                known * e["trocar_placement_meridian_mm"] + e["trocar_detection_meridian_mm"],
            )
            trocars_bw.append(c_b + rot_b @ believed)

    # §7 Function 4 in the believed world
    c_prime = c_b + rot_b @ centre_b
    selected, best = 0, math.inf
    for i, trocar in enumerate(trocars_bw):
        dx = abs(trocar[0] - c_prime[0])
        if dx < best:  # first minimum on ties
            selected, best = i, dx
    rcm = trocars_bw[selected]
    v = c_prime - rcm
    v_s = _rz(-psi_side) @ v
    theta_ini_req = math.atan2(-v_s[1], -v_s[2])
    lo = deg(p["theta_ini_deg"] - p["theta_ini_range_deg"])
    hi = deg(p["theta_ini_deg"] + p["theta_ini_range_deg"])
    theta_ini = min(max(theta_ini_req, lo), hi)
    frame = _rz(psi_side) @ _rx(-theta_ini)
    gamma = _joints_1(frame, v)[0]
    s0 = _initial_position_1(gamma, p)

    # §9 execution, every world point relative to the true eye centre c_w
    trocar_w = rot_w @ trocars_true[selected]
    dock = trocar_w if p["rcm"] == "true_trocar" else rcm - c_w
    normal = dock / _norm(dock)
    tangent = _tangent_1(dock)
    binormal = np.cross(normal, tangent)
    rcm_w = (dock + e["rcm_offset_axial_mm"] * normal + e["rcm_offset_ring_mm"] * tangent
             + e["rcm_offset_meridian_mm"] * binormal)
    registration = _rot(binormal, deg(e["trocar_pitch_deg"]))
    if p["trocar_angles"] == "registration":
        registration = (_rot(normal, deg(e["trocar_yaw_deg"])) @ registration
                        @ _rot(tangent, deg(e["trocar_roll_deg"])))
    frame_w = _rz(deg(e["robot_alignment_z_deg"])) @ registration @ frame
    free = p["instrument_length_mm"] - p["instrument_insert_mm"]
    bend_x = math.atan(e["instrument_offset_x_mm"] / free)
    bend_y = math.atan(e["instrument_offset_y_mm"] / free)
    off2, off4 = deg(e["joint_offset_theta2_deg"]), deg(e["joint_offset_theta4_deg"])
    off_z = e["joint_offset_depth_mm"] + e["instrument_attachment_mm"]

    per_target = {key: [] for key in TARGET_KEYS}
    for t_b, t_wb in zip(targets_b, targets_wb, strict=True):
        theta2, theta4, depth = _joints_1(frame, c_b + rot_b @ t_b - rcm)  # §8 planned
        t2e, t4e, ze = theta2 + off2 + bend_x, theta4 + off4 + bend_y, depth + off_z
        u = frame_w @ _rx(t4e) @ _ry(t2e) @ np.array([0.0, 0.0, -1.0])
        rcm_u = float(rcm_w @ u)
        s_hit = -rcm_u + math.sqrt(max(rcm_u**2 + rw**2 - float(rcm_w @ rcm_w), 0.0))
        if s_hit <= 1e-9:  # misses the retina
            s_hit = ze
        hit = rcm_w + s_hit * u
        target_w = rot_w @ t_wb
        r2, r4, rz = _joints_1(frame_w, target_w - rcm_w)  # required commands
        need2, need4, needz = r2 - off2 - bend_x, r4 - off4 - bend_y, rz - off_z
        per_target["theta2_deg"].append(math.degrees(theta2))
        per_target["theta4_deg"].append(math.degrees(theta4))
        per_target["depth_mm"].append(depth)
        per_target["theta2_error_deg"].append(math.degrees(theta2 - need2))
        per_target["theta4_error_deg"].append(math.degrees(theta4 - need4))
        per_target["depth_error_mm"].append(depth - needz)
        per_target["tip_error_mm"].append(_norm(hit - target_w))
        per_target["tip_gap_mm"].append(s_hit - ze)

    vis = (
        _rx(deg(e["microscope_level_x_deg"]))
        @ _ry(deg(e["microscope_level_y_deg"]))
        @ rot_w
        @ _p_fov2_1(alpha_w, beta_w, rw)
    )
    return {
        **per_target,
        "alpha_deg": math.degrees(alpha),
        "beta_deg": math.degrees(beta),
        "trocar_index": selected,
        "theta_ini_deg": math.degrees(theta_ini),
        "gamma_deg": math.degrees(gamma),
        "initial_position_mm": s0,
        "visible_centre_error_mm": _norm(vis - rot_w @ centre_wb),
        "rcm_error_mm": _norm(rcm_w - trocar_w),
    }


def simulate_loop(params: dict, perturbations: np.ndarray) -> dict[str, np.ndarray]:
    """Plan and execute every sample in a plain Python loop (§4-§9).

    ``perturbations`` is (n, 34) with columns :data:`PERTURBATION_FIELDS`. Returns the planned
    joints ``theta2_deg``, ``theta4_deg``, ``depth_mm`` and the errors of §9 as (n, T) arrays, and
    the per-sample plan quantities (commanded tilt, trocar index, theta_ini, gamma, initial
    position) and ``visible_centre_error_mm`` as (n,) arrays.
    """
    p = _resolve(params)
    x = _perturbation_matrix(perturbations)
    n, n_targets = x.shape[0], p["targets_deg"].shape[0]
    out = {key: np.empty((n, n_targets)) for key in TARGET_KEYS}
    out.update({key: np.empty(n) for key in SAMPLE_KEYS})
    out["trocar_index"] = np.empty(n, dtype=int)
    for i in range(n):
        one = _simulate_one(p, x[i])
        for key in TARGET_KEYS:
            out[key][i] = one[key]
        for key in SAMPLE_KEYS:
            out[key][i] = one[key]
    return out


# ---------------------------------------------------------------------------------------------
# Vectorised implementation: broadcast over samples (leading axis n).
# ---------------------------------------------------------------------------------------------


def _rx_n(a: np.ndarray) -> np.ndarray:
    """Stack of rotx (§1): (n,) radians -> (n, 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2
    )


def _ry_n(a: np.ndarray) -> np.ndarray:
    """Stack of roty (§1)."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2
    )


def _rz_n(a: np.ndarray) -> np.ndarray:
    """Stack of rotz (§1)."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def _rot_n(axis: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Stack of Rodrigues rotations (§1): axes (n, 3), angles (n,) -> (n, 3, 3)."""
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack(
        [np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2
    )
    s = np.sin(a)[..., None, None]
    c = np.cos(a)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _apply(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """m (n, 3, 3) times v (n, 3) or (n, T, 3)."""
    if v.ndim == m.ndim - 1:
        return np.einsum("nij,nj->ni", m, v)
    return np.einsum("nij,ntj->nti", m, v)


def _apply_t(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """m^T (n, 3, 3) times v (n, 3) or (n, T, 3)."""
    if v.ndim == m.ndim - 1:
        return np.einsum("nji,nj->ni", m, v)
    return np.einsum("nji,ntj->nti", m, v)


def _tangent_n(p: np.ndarray) -> np.ndarray:
    """Ring tangent of the trocar frame (§5): ``(p x e_z) / |p x e_z| = (p_y, -p_x, 0) / ...``."""
    t = np.stack([p[..., 1], -p[..., 0], np.zeros_like(p[..., 0])], -1)
    return t / np.linalg.norm(t, axis=-1, keepdims=True)


def _move_n(p: np.ndarray, ring_mm: np.ndarray, meridian_mm: np.ndarray) -> np.ndarray:
    """Ring then meridian move on the sphere (§5), p (n, 3)."""
    rho_p = np.hypot(p[:, 0], p[:, 1])
    q = _apply(_rz_n(-ring_mm / rho_p), p)
    return _apply(_rot_n(_tangent_n(q), -meridian_mm / np.linalg.norm(q, axis=-1)), q)


def _joints_n(frame: np.ndarray, v: np.ndarray):
    """Function 5 (§8) of v (n, 3) or (n, T, 3) in frames (n, 3, 3): theta2, theta4 [rad], Z."""
    w = _apply_t(frame, v)
    k = np.linalg.norm(w, axis=-1)
    return np.arcsin(-w[..., 0] / k), np.arctan2(w[..., 1], -w[..., 2]), k


def _centre_n(s0, stroke, lever, offset):
    """Working-angle centre of theta2 at actuator position s0 (§7)."""
    return 0.5 * (
        np.arctan((-stroke - s0 - offset) / lever) + np.arctan((stroke - s0 - offset) / lever)
    )


def _initial_position_n(gamma: np.ndarray, p: dict) -> np.ndarray:
    """Initial actuator position s0 [mm] (§7), brute-force grid argmin or the exact root."""
    stroke, lever, offset = p["stroke_mm"], p["lever_mm"], p["stroke_offset_mm"]
    if p["initial_position"] == "exact":
        t = np.tan(2.0 * gamma)
        big = lever**2 + stroke**2
        u = -t * big / (lever + np.sqrt(lever**2 + t**2 * big))
        return np.clip(u - offset, -stroke, stroke)
    n_grid = int(round(2.0 * stroke / p["grid_step_mm"]))
    grid = -stroke + np.arange(n_grid + 1) * p["grid_step_mm"]
    dist = np.abs(_centre_n(grid, stroke, lever, offset)[None, :] - gamma[:, None])
    return grid[np.argmin(dist, axis=1)]  # argmin returns the first minimum


def simulate_vectorised(params: dict, perturbations: np.ndarray) -> dict[str, np.ndarray]:
    """The model of :func:`simulate_loop`, broadcast over samples with NumPy (§4-§9).

    Same arguments and returned dict; no Python loop over samples (only over the three trocars).
    """
    p = _resolve(params)
    x = _perturbation_matrix(perturbations)
    e = {name: x[:, i] for i, name in enumerate(PERTURBATION_FIELDS)}
    n = x.shape[0]
    rad = np.radians
    r0 = float(p["radius_mm"])
    rw = r0 + e["eye_radius_mm"]  # (n,)
    angles = np.concatenate([p["targets_deg"], p["centre_deg"][None, :]], axis=0)  # (T+1, 2)

    # §9 belief and world of the targets (and the centre, the last row), (n, T+1, 3)
    if not p["through_image"]:
        belief = np.broadcast_to(
            polar_to_point(angles[:, 0], angles[:, 1], r0), (n,) + angles.shape[:1] + (3,)
        )
        world = polar_to_point(angles[None, :, 0], angles[None, :, 1], rw[:, None])
    else:
        img = {
            "fov_deg": p["fov_deg"],
            "centre_x_px": p["centre_x_px"],
            "centre_y_px": p["centre_y_px"],
        }
        k2_nominal = kappa2_deg(p["kappa_deg"], p["nodal_mm"], r0)
        clicks = point_to_pixel(
            polar_to_point(angles[:, 0], angles[:, 1], r0),
            radius_mm=r0,
            d_pixel=p["d_pixel"],
            kappa2_angle_deg=k2_nominal,
            **img,
        )  # (T+1, 2)
        outside = np.hypot(clicks[:, 0] - p["centre_x_px"], clicks[:, 1] - p["centre_y_px"])
        if np.any(outside > p["d_pixel"] / 2.0):
            th, ph = angles[int(np.argmax(outside))]
            raise ValueError(f"target ({th:g}, {ph:g}) deg lies outside the fundus image")
        d_pixel_belief = p["d_pixel"] * (1.0 + e["d_pixel_percent"] / 100.0)
        belief = pixel_to_point(
            clicks[None],
            radius_mm=r0,
            d_pixel=d_pixel_belief[:, None],
            kappa2_angle_deg=k2_nominal if p["compensate_kappa"] else 0.0,
            **img,
        )
        world = pixel_to_point(
            clicks[None],
            radius_mm=rw[:, None],
            d_pixel=p["d_pixel"],
            kappa2_angle_deg=kappa2_deg(p["kappa_deg"] + e["kappa_deg"], p["nodal_mm"], rw)[
                :, None
            ],
            **img,
        )
    targets_b, centre_b = belief[:, :-1], belief[:, -1]
    targets_wb, centre_wb = world[:, :-1], world[:, -1]

    # §9 reconstruction error of the believed targets (not the centre), (n, T, 3)
    d_theta = rad(e["target_theta_deg"])[:, None]
    d_phi = rad(e["target_phi_deg"])[:, None]
    phi_t = rad(p["targets_deg"][:, 1])[None, :] + d_phi
    rotated = np.stack(
        [
            targets_b[..., 0] * np.cos(d_phi) + targets_b[..., 1] * np.sin(d_phi),
            -targets_b[..., 0] * np.sin(d_phi) + targets_b[..., 1] * np.cos(d_phi),
            targets_b[..., 2],
        ],
        -1,
    )  # rotz(-dphi)
    axis = np.stack([np.sin(phi_t), np.cos(phi_t), np.zeros_like(phi_t)], -1)
    # Rodrigues about the unit axis by -dtheta
    c, s_ = np.cos(-d_theta)[..., None], np.sin(-d_theta)[..., None]
    targets_b = (rotated * c + np.cross(axis, rotated) * s_
                 + axis * np.sum(axis * rotated, -1, keepdims=True) * (1.0 - c))

    # §6 Function 3 on the belief; §9 world and detected tilt
    limit = rad(p["tilt_limit_deg"])
    alpha_req = 0.5 * np.arcsin(-centre_b[:, 1] / r0)
    beta_req = 0.5 * np.arcsin(centre_b[:, 0] / (r0 * np.cos(2.0 * alpha_req)))
    alpha = np.clip(alpha_req, -limit, limit)
    beta = np.clip(beta_req, -limit, limit)
    alpha_w, beta_w = alpha + rad(e["eye_tilt_x_deg"]), beta + rad(e["eye_tilt_y_deg"])
    alpha_b, beta_b = (
        alpha_w + rad(e["eye_detection_x_deg"]),
        beta_w + rad(e["eye_detection_y_deg"]),
    )
    rot_w = _ry_n(beta_w) @ _rx_n(alpha_w)
    rot_b = _ry_n(beta_b) @ _rx_n(alpha_b)

    # §9 eye centres, (n, 3)
    c_w = np.stack([e["eye_centre_x_mm"], e["eye_centre_y_mm"], e["eye_centre_z_mm"]], -1)
    c_b = np.stack(
        [e["eye_centre_detection_x_mm"], e["eye_centre_detection_y_mm"],
         e["eye_centre_detection_z_mm"]], -1)
    if p["eye_reference"] == "limbus":
        c_b = c_b + _apply(rot_w - rot_b, np.broadcast_to([0.0, 0.0, r0], (n, 3)))

    # §5, §9 trocars, (n, 3 trocars, 3)
    phi_side, psi_side = _side_angles(p["side"])
    rho = float(p["ring_radius_mm"])
    known = 1.0 if p["placement_known"] else 0.0
    ring_b = known * e["trocar_placement_ring_mm"] + e["trocar_detection_ring_mm"]
    meridian_b = known * e["trocar_placement_meridian_mm"] + e["trocar_detection_meridian_mm"]
    trocars_true, trocars_bw = [], []
    for off in p["offsets_deg"]:
        phi = phi_side + rad(off)
        xy = np.broadcast_to([-rho * np.cos(phi), rho * np.sin(phi)], (n, 2))
        base_b = np.concatenate([xy, np.full((n, 1), np.sqrt(r0**2 - rho**2))], axis=1)
        base_w = np.concatenate([xy, np.sqrt(rw**2 - rho**2)[:, None]], axis=1)
        true = _move_n(base_w, e["trocar_placement_ring_mm"], e["trocar_placement_meridian_mm"])
        if p["trocar_angles"] == "placement":
            t_ax = _tangent_n(true)
            b_ax = np.cross(true / np.linalg.norm(true, axis=-1, keepdims=True), t_ax)
            true = _apply(_rot_n(b_ax, rad(e["trocar_yaw_deg"])),
                          _apply(_rot_n(t_ax, rad(e["trocar_roll_deg"])), true))
        trocars_true.append(true)
        if p["trocar_position"] == "tracked":
            seen = _move_n(true, e["trocar_detection_ring_mm"], e["trocar_detection_meridian_mm"])
            trocars_bw.append(c_w + _apply(rot_w, seen))
        else:
            trocars_bw.append(c_b + _apply(rot_b, _move_n(base_b, ring_b, meridian_b)))
    trocars_true = np.stack(trocars_true, axis=1)
    trocars_bw = np.stack(trocars_bw, axis=1)

    # §7 Function 4 in the believed world
    c_prime = c_b + _apply(rot_b, centre_b)
    selected = np.argmin(np.abs(trocars_bw[:, :, 0] - c_prime[:, None, 0]), axis=1)
    rows = np.arange(n)
    rcm = trocars_bw[rows, selected]
    v = c_prime - rcm
    v_s = _apply(_rz_n(np.full(n, -psi_side)), v)
    theta_ini = np.clip(
        np.arctan2(-v_s[:, 1], -v_s[:, 2]),
        rad(p["theta_ini_deg"] - p["theta_ini_range_deg"]),
        rad(p["theta_ini_deg"] + p["theta_ini_range_deg"]),
    )
    frame = _rz_n(np.full(n, psi_side)) @ _rx_n(-theta_ini)
    gamma = _joints_n(frame, v)[0]
    s0 = _initial_position_n(gamma, p)

    # §8 Function 5, (n, T)
    targets_bw = c_b[:, None, :] + _apply(rot_b, targets_b)
    theta2, theta4, depth = _joints_n(frame, targets_bw - rcm[:, None, :])

    # §9 execution, relative to the true eye centre
    trocar_w = _apply(rot_w, trocars_true[rows, selected])
    dock = trocar_w if p["rcm"] == "true_trocar" else rcm - c_w
    normal = dock / np.linalg.norm(dock, axis=-1, keepdims=True)
    tangent = _tangent_n(dock)
    binormal = np.cross(normal, tangent)
    rcm_w = (dock + e["rcm_offset_axial_mm"][:, None] * normal
             + e["rcm_offset_ring_mm"][:, None] * tangent
             + e["rcm_offset_meridian_mm"][:, None] * binormal)
    registration = _rot_n(binormal, rad(e["trocar_pitch_deg"]))
    if p["trocar_angles"] == "registration":
        registration = (_rot_n(normal, rad(e["trocar_yaw_deg"])) @ registration
                        @ _rot_n(tangent, rad(e["trocar_roll_deg"])))
    frame_w = _rz_n(rad(e["robot_alignment_z_deg"])) @ registration @ frame
    free = p["instrument_length_mm"] - p["instrument_insert_mm"]
    bend_x = np.arctan(e["instrument_offset_x_mm"] / free)[:, None]
    bend_y = np.arctan(e["instrument_offset_y_mm"] / free)[:, None]
    off2 = rad(e["joint_offset_theta2_deg"])[:, None]
    off4 = rad(e["joint_offset_theta4_deg"])[:, None]
    off_z = (e["joint_offset_depth_mm"] + e["instrument_attachment_mm"])[:, None]
    t2e, t4e, ze = theta2 + off2 + bend_x, theta4 + off4 + bend_y, depth + off_z
    # rotx(t4e) roty(t2e) (0, 0, -1) in closed form (§8)
    local = np.stack([-np.sin(t2e), np.cos(t2e) * np.sin(t4e), -np.cos(t2e) * np.cos(t4e)], -1)
    u = _apply(frame_w, local)
    rcm_u = np.einsum("ni,nti->nt", rcm_w, u)
    s_hit = -rcm_u + np.sqrt(
        np.maximum(rcm_u**2 + (rw**2 - np.sum(rcm_w**2, -1))[:, None], 0.0))
    s_hit = np.where(s_hit <= 1e-9, ze, s_hit)  # misses the retina
    hit = rcm_w[:, None, :] + s_hit[..., None] * u
    targets_w = _apply(rot_w, targets_wb)
    r2, r4, rz = _joints_n(frame_w, targets_w - rcm_w[:, None, :])
    need2, need4, needz = r2 - off2 - bend_x, r4 - off4 - bend_y, rz - off_z

    # §6/§9 visible-area centre
    a2, b2 = 2.0 * alpha_w, 2.0 * beta_w
    p_fov2 = rw[:, None] * np.stack(
        [np.sin(b2) * np.cos(a2), -np.sin(a2), -np.cos(a2) * np.cos(b2)], -1
    )
    vis = _apply(
        _rx_n(rad(e["microscope_level_x_deg"])) @ _ry_n(rad(e["microscope_level_y_deg"])) @ rot_w,
        p_fov2,
    )
    return {
        "theta2_deg": np.degrees(theta2),
        "theta4_deg": np.degrees(theta4),
        "depth_mm": depth,
        "theta2_error_deg": np.degrees(theta2 - need2),
        "theta4_error_deg": np.degrees(theta4 - need4),
        "depth_error_mm": depth - needz,
        "tip_error_mm": np.linalg.norm(hit - targets_w, axis=-1),
        "tip_gap_mm": s_hit - ze,
        "alpha_deg": np.degrees(alpha),
        "beta_deg": np.degrees(beta),
        "trocar_index": selected.astype(int),
        "theta_ini_deg": np.degrees(theta_ini),
        "gamma_deg": np.degrees(gamma),
        "initial_position_mm": s0,
        "visible_centre_error_mm": np.linalg.norm(vis - _apply(rot_w, centre_wb), axis=-1),
        "rcm_error_mm": np.linalg.norm(rcm_w - trocar_w, axis=-1),
    }
