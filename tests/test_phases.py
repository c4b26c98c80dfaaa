"""t*, SiR and the phase budgets on hand-made trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from ds_mission.analysis.config import MapSettings, PhaseSettings
from ds_sim.rollout import POINT_FIELDS, Episodes, Evaluation, Trajectories
from ds_mission.analysis.phases import phase_maps, phase_summary, phase_table, split_flight, transition_index
from ds_sim.config import GliderParams, make_config

G = GliderParams()
Z0, DELTA = 3.0, 0.6  # band [1.8, 4.2] m
T_C = G.t_c  # ~1.475 s, hold 3 t_c ~ 4.43 s


def _inside(n: int) -> np.ndarray:
    return Z0 + 1.5 * DELTA * np.sin(np.linspace(0.0, 6 * np.pi, n))  # stays within +-1.5 delta


def test_t_star_is_start_of_first_long_stretch_outside():
    dt = 0.05
    t = np.arange(0.0, 30.0, dt)
    z = np.where(t < 10.0, _inside(t.size), Z0 + 3 * DELTA)
    k = transition_index(t, z, Z0, DELTA, T_C)
    assert k is not None and t[k] == pytest.approx(10.0, abs=dt / 2)


def test_short_excursion_is_ignored_and_later_long_one_found():
    dt = 0.05
    t = np.arange(0.0, 40.0, dt)
    z = _inside(t.size)
    z[(t >= 5.0) & (t < 8.0)] = Z0 - 2.5 * DELTA  # 3 s below the band: shorter than 3 t_c
    z[t >= 20.0] = Z0 + 2.5 * DELTA  # 20 s above the band
    k = transition_index(t, z, Z0, DELTA, T_C)
    assert t[k] == pytest.approx(20.0, abs=dt / 2)


def test_hold_boundary_and_flights_without_t_star():
    t = np.arange(0.0, 20.0, 0.01)
    assert transition_index(t, _inside(t.size), Z0, DELTA, T_C) is None
    z = _inside(t.size)
    z[t >= 17.0] = Z0 + 3 * DELTA  # outside until the end, but only 3 s < 3 t_c
    assert transition_index(t, z, Z0, DELTA, T_C) is None
    z = _inside(t.size)
    hold = 3 * T_C
    z[(t >= 5.0) & (t <= 5.0 + hold + 0.005)] = Z0 + 3 * DELTA  # just long enough
    assert t[transition_index(t, z, Z0, DELTA, T_C)] == pytest.approx(5.0, abs=0.006)
    z[(t > 5.0 + hold - 0.02)] = Z0  # now just too short
    assert transition_index(t, z, Z0, DELTA, T_C) is None


def _flight(t: np.ndarray, z: np.ndarray, u: np.ndarray, v_net: np.ndarray) -> dict[str, np.ndarray]:
    flight = {k: np.zeros(t.size) for k in POINT_FIELDS}
    flight.update(time=t, z=z, u=u, v_net=v_net)
    return flight


def test_split_flight_budgets_and_ks():
    t = np.arange(0.0, 30.0, 0.05)
    ds = t < 12.0
    z = np.where(ds, _inside(t.size), Z0 + 3 * DELTA)
    u = np.where(ds, 14.0 + t, 20.0)  # u(t*) = 20 m/s
    u[-1] = 16.0
    v_net = np.where(ds, 2.0, 12.0)
    out = split_flight(_flight(t, z, u, v_net), Z0, DELTA, G)
    k = int(np.argmax(~ds))
    assert out["t_star"] == pytest.approx(t[k])
    assert out["u_star"] == 20.0 and out["z_star_rel"] == pytest.approx(3 * DELTA)
    m, g = G.mass, G.gravity
    assert out["dek_ds"] == pytest.approx(0.5 * m * (20.0**2 - 14.0**2))
    assert out["dek_tg"] == pytest.approx(0.5 * m * (16.0**2 - 20.0**2))
    assert out["dep_ds"] == pytest.approx(m * g * (z[k] - z[0]))
    assert out["dep_tg"] == pytest.approx(0.0)
    assert out["de_ds"] == pytest.approx(out["dek_ds"] + out["dep_ds"])
    assert out["vnet_ds"] == pytest.approx(2.0) and out["vnet_tg"] == pytest.approx(12.0)
    assert out["ks_p"] < 1e-10 and out["significant"] == 1.0


def _evaluation(flights: list[dict[str, np.ndarray]], outcomes: list[str]) -> Evaluation:
    n = len(flights)
    ones = np.ones(n)
    episodes = Episodes(
        seed=np.arange(n), psi_t_deg=np.linspace(10.0, 170.0, n), w_ref=10 * ones, delta=DELTA * ones, z0=Z0 * ones,
        psi_w_deg=90 * ones, target_distance=512 * ones, target_speed=0 * ones, target_heading_deg=0 * ones,
        outcome=np.array(outcomes), crash_reason=np.array([""] * n),
        decisions=np.array([f["time"].size - 1 for f in flights]),
        duration=np.array([f["time"][-1] for f in flights]), final_distance=0 * ones, clipped_actions=np.zeros(n, int),
    )
    offsets = np.concatenate([[0], np.cumsum([f["time"].size for f in flights])])
    data = {k: np.concatenate([f[k] for f in flights]).astype(np.float32) for k in POINT_FIELDS}
    return Evaluation(make_config(), episodes, Trajectories(offsets, data))


def test_sir_counts_significant_successful_flights():
    fine = np.arange(0.0, 30.0, 0.05)
    two_phase = _flight(fine, np.where(fine < 12, _inside(fine.size), Z0 + 3 * DELTA), 15 + 0 * fine, 0 * fine)
    no_t_star = _flight(fine, _inside(fine.size), 15 + 0 * fine, 0 * fine)
    coarse = np.arange(7) * 1.5  # 3 DS samples, 4 TG samples spanning 4.5 s >= 3 t_c: KS p >= 2/35
    too_few = _flight(coarse, np.array([Z0, Z0, Z0, 9.0, 9.1, 9.2, 9.3]), 15 + 0 * coarse, 0 * coarse)
    crashed = two_phase
    ev = _evaluation([two_phase, no_t_star, too_few, crashed], ["success", "success", "success", "crash"])
    table = phase_table(ev, PhaseSettings())
    assert table["episode"].tolist() == [0, 1, 2]
    assert table["significant"].tolist() == [1.0, 0.0, 0.0]
    assert np.isfinite(table["t_star"]).tolist() == [True, False, True]
    assert table["ks_p"][2] == pytest.approx(2 / 35, rel=1e-6)
    summary = phase_summary(table)
    assert summary["sir"]["rate"] == pytest.approx(1 / 3)  # over every successful flight
    assert summary["sir_with_t_star"]["rate"] == pytest.approx(1 / 2)  # over the two with a t*
    assert summary["sir_with_t_star"]["trials"] == 2
    assert summary["with_t_star"]["count"] == 2 and summary["with_t_star"]["rate"] == pytest.approx(2 / 3)
    maps = phase_maps(table, MapSettings(min_count=1))
    assert np.nansum(maps["sir"].count) == 3  # SiR over every successful flight
    assert np.nansum(maps["t_star"].count) == 2  # the rest over flights with a t*
