"""Background fields in the world frame (east-north-up, metres, nT).

The geomagnetic field is uniform over the array: from total/inclination/declination or from the
IGRF (ppigrf). Local sources (dipole anomalies) come from magpylib, which works in SI units
(m, A m^2, T); we convert to nT at this boundary and nowhere else.
"""

from __future__ import annotations

import datetime as _dt

import magpylib as magpy
import numpy as np

T_TO_NT = 1e9


def geomagnetic_enu(total_nT: float, inclination_deg: float, declination_deg: float) -> np.ndarray:
    """Uniform geomagnetic vector (E, N, U) in nT.

    Inclination is positive downwards (northern hemisphere), declination positive east of north.
    """
    inc, dec = np.deg2rad(inclination_deg), np.deg2rad(declination_deg)
    horizontal = total_nT * np.cos(inc)
    return np.array([horizontal * np.sin(dec), horizontal * np.cos(dec), -total_nT * np.sin(inc)])


def igrf_enu(lat_deg: float, lon_deg: float, alt_m: float, date: _dt.date) -> np.ndarray:
    """IGRF main field (E, N, U) in nT at a geodetic place and date, via ppigrf."""
    import ppigrf

    when = _dt.datetime(date.year, date.month, date.day)
    be, bn, bu = ppigrf.igrf(lon_deg, lat_deg, alt_m / 1000.0, when)
    return np.array([float(np.ravel(be)[0]), float(np.ravel(bn)[0]), float(np.ravel(bu)[0])])


def geomagnetic_of(geo) -> np.ndarray:
    """The uniform background (E, N, U) nT of a scenario's field.geomagnetic (None: no background).

    The IGRF is evaluated here, not when the scenario is validated (io checks the inputs' ranges).
    """
    if geo is None:
        return np.zeros(3)
    if geo.total is not None:
        return geomagnetic_enu(geo.total, geo.inclination, geo.declination)
    if geo.vector_enu is not None:
        return geo.vector_enu
    ig = geo.igrf
    return igrf_enu(ig.lat, ig.lon, ig.alt_m, ig.date)


def dipole_field_closed_form(position_m, moment_Am2, points_m) -> np.ndarray:
    """B = mu0/(4 pi) (3 (m.r) r / r^5 - m / r^3), nT; a reference for testing magpylib."""
    r = np.atleast_2d(points_m) - np.asarray(position_m, dtype=float)
    m = np.asarray(moment_Am2, dtype=float)
    rn = np.linalg.norm(r, axis=1, keepdims=True)
    mu0_4pi = 1e-7  # T m / A
    return mu0_4pi * T_TO_NT * (3 * (r @ m)[:, None] * r / rn**5 - m / rn**3)


class Field:
    """The total field: uniform geomagnetic vector plus magpylib sources.

    geomagnetic_enu_nT: (3,) nT; sources: io.schema's DipoleSource / LinearSource (or objects with
    their kind, position, moment, moment_scale, gradient).
    """

    def __init__(self, geomagnetic_enu_nT, sources=()):
        self.geomagnetic = np.asarray(geomagnetic_enu_nT, dtype=float)
        self.linear_gradient = sum((np.asarray(s.gradient, float) for s in sources if s.kind == "linear"),
                                   np.zeros((3, 3)))
        self._sources = [self._build(s) for s in sources if s.kind != "linear"]
        self._collection = magpy.Collection(*self._sources) if self._sources else None

    @staticmethod
    def _build(spec):
        if spec.kind == "dipole":
            return magpy.misc.Dipole(position=tuple(spec.position), moment=tuple(spec.moment_scale * spec.moment))
        raise ValueError(f"unknown source kind {spec.kind!r}")

    def B(self, points_m) -> np.ndarray:
        """Field at world points (..., 3) m -> (..., 3) nT."""
        p = np.asarray(points_m, dtype=float)
        flat = p.reshape(-1, 3)
        out = self.geomagnetic + flat @ self.linear_gradient.T
        if self._collection is not None:
            out += np.asarray(magpy.getB(self._collection, flat, sumup=True)).reshape(-1, 3) * T_TO_NT
        return out.reshape(p.shape)

    def gradient(self, point_m, step_m: float = 1e-3) -> np.ndarray:
        """Point gradient tensor G_ij = dB_i/dx_j (nT/m) at one world point.

        Central differences of the magpylib field with a 1 mm step: the truncation error is
        ~ (step/r)^2 relative, below 1e-7 for sources further than 3 m.
        """
        p = np.asarray(point_m, dtype=float)
        offsets = np.vstack([np.eye(3), -np.eye(3)]) * step_m
        b = self.B(p + offsets)
        return (b[:3] - b[3:]).T / (2 * step_m)
