"""Shared fixtures: presets, the design note's example vehicle, helpers."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from vdm_traffic.vehicle.params import load_preset, with_overrides
from vdm_traffic.vehicle.state import compile_params

ROOT = Path(__file__).resolve().parents[1]
SHARED_SCENARIOS = ROOT.parent / "shared" / "scenarios"


@pytest.fixture(scope="session")
def sedan():
    """The DESIGN.md example vehicle (m 1500, I_z 2500, l_f 1.1, l_r 1.6, C_af 55k, C_ar 60k)."""
    return load_preset("midsize-sedan")


@pytest.fixture(scope="session")
def sedan_mp(sedan):
    return compile_params(sedan)


def linear_reference(p):
    """Known answers of the linear bicycle model computed from the parameters (DESIGN.md section 2)."""
    m, iz, lf, lr = p.mass, p.inertia_z, p.lf, p.lr
    cf, cr = 2 * p.cornering_stiffness_front, 2 * p.cornering_stiffness_rear
    wheelbase = lf + lr
    k = m / wheelbase * (lr / cf - lf / cr)

    def yaw_gain(u):
        return u / (wheelbase + k * u * u)

    def sideslip_gain(u):
        return (lr / wheelbase - m * lf * u * u / (cr * wheelbase**2)) / (1 + k * u * u / wheelbase)

    def wn_zeta(u):
        two_zeta_wn = (cf + cr) / (m * u) + (cf * lf**2 + cr * lr**2) / (iz * u)
        wn = math.sqrt(cf * cr * wheelbase**2 / (m * iz * u * u) * (1 + k * u * u / wheelbase))
        return wn, two_zeta_wn / (2 * wn)

    def bank_yaw_rate(u, phi):
        return u * k * 9.80665 * math.sin(phi) / (wheelbase + k * u * u)

    return {"K": k, "L": wheelbase, "yaw_gain": yaw_gain, "sideslip_gain": sideslip_gain, "wn_zeta": wn_zeta,
            "bank_yaw_rate": bank_yaw_rate, "cf": cf, "cr": cr}


def vehicle(name="midsize-sedan", **overrides):
    return compile_params(with_overrides(load_preset(name), overrides))
