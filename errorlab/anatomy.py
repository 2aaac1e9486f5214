"""Landmarks the fundus figures draw: the fovea, the optic disc and the trocars.

These are for orientation on the figures only; nothing in the model uses them.

* The fovea is where the model puts it: the visual axis meets the retina kappa2 from the
  posterior pole (seed Eqs. (foveaconpensate1-2), ``model.eye.fovea_angle_deg``), on the
  horizontal meridian, toward 3 o'clock for kappa > 0 (docs/model.md section 4).
* The optic disc is schematic: its centre ``FOVEA_TO_DISC_MM`` of retinal arc from the
  fovea on the other side of the posterior pole (nasal), on the same meridian (its small
  vertical offset is left out), with a diameter of ``DISC_DIAMETER_MM``; typical adult
  values, not the seed's.
* The trocars are the scenario's layout (docs/model.md section 5), about 46 deg from the
  anterior pole: far outside a map of the posterior retina, so figures mark their clock
  angles at the map's rim.

Positions are (theta, phi) [deg] in the eye's body frame, as seen from the microscope;
with ``scenario.eye.laterality = "left"`` the scenario is already mirrored
(docs/model.md section 13), so the landmarks are too.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

FOVEA_TO_DISC_MM = 4.0
DISC_DIAMETER_MM = 1.8


class Landmarks(NamedTuple):
    fovea_deg: list  # [theta, phi]
    disc_deg: list  # [theta, phi] of the disc centre
    disc_radius_deg: float  # angle about the eye centre
    trocars_deg: list  # [[theta, phi], ...] in the order of offsets_deg
    offsets_deg: list  # the layout's clock offsets [deg]
    main_trocar: int  # index of the trocar at offset 0 (or the first)
    side: int  # o'clock side of the robot
    laterality: str  # "right" or "left"


def landmarks(scenario, laterality: str = "right") -> Landmarks:
    """The landmarks of a scenario (module docstring)."""
    eye = scenario.eye
    r = float(eye.radius_mm)
    kappa2, p = _model_geometry(float(eye.kappa_deg), float(eye.nodal_mm), r, scenario.layout)
    kappa2 = float(kappa2)
    fovea_side = 90.0 if kappa2 >= 0 else 270.0
    disc_angle = np.degrees(FOVEA_TO_DISC_MM / r) - abs(kappa2)
    disc = [180.0 - abs(disc_angle), (fovea_side + (180.0 if disc_angle >= 0 else 0.0)) % 360]
    p = np.asarray(p)
    theta = np.degrees(np.arctan2(np.hypot(p[:, 0], p[:, 1]), p[:, 2]))
    phi = np.degrees(np.arctan2(p[:, 1], -p[:, 0])) % 360.0
    offsets = list(np.atleast_1d(np.asarray(scenario.layout.offsets_deg, dtype=float)))
    main = int(np.argmin(np.abs(offsets)))
    return Landmarks([180.0 - abs(kappa2), fovea_side], [float(disc[0]), float(disc[1])],
                     float(np.degrees(0.5 * DISC_DIAMETER_MM / r)),
                     [[float(a), float(b)] for a, b in zip(theta, phi, strict=True)],
                     [float(o) for o in offsets], main,
                     int(scenario.layout.side), laterality)


def _geometry(kappa_deg, nodal_mm, radius_mm, layout):
    from .model.eye import fovea_angle_deg
    from .model.scene import trocar_positions

    return fovea_angle_deg(kappa_deg, nodal_mm, radius_mm), trocar_positions(layout, radius_mm)


def _model_geometry(kappa_deg: float, nodal_mm: float, radius_mm: float, layout):
    """kappa2 [deg] and the trocar points, from the model's own functions, as one program
    kept on disk (``traced``): called op by op they were 30 small programs to trace,
    lower and look up in every run."""
    from .model.checks import check_interval, check_positive

    # fovea_angle_deg's own checks, which a traced call skips (its values are tracers)
    check_interval("kappa_deg", kappa_deg, -45.0, 45.0, unit="deg")
    check_positive("radius_mm", radius_mm, unit="mm")
    global _GEOMETRY
    if _GEOMETRY is None:
        from .traced import cached

        _GEOMETRY = cached(_geometry, "landmark_geometry", keep_results=True)
    return _GEOMETRY(*(np.float64(v) for v in (kappa_deg, nodal_mm, radius_mm)), layout)


_GEOMETRY = None
