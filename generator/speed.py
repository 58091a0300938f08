"""The speed preset: speed.preset = "fast" rewrites a validated scenario's wall speeds, time step and thermo interval
from three dimensionless criteria (FAST_CRITERIA, each also a [speed] key); "paper" keeps the scenario's own. Called
by scenario validation (generator/scenario.py), so the resolved scenario carries the result. SI units.
"""
from __future__ import annotations

import math

from demspec.generator import physics
from demspec.generator.estimates import compaction_duration_upper_bound, mean_radius, smallest_radius, \
    stage_time_step


__all__ = ["FAST_CRITERIA", "SPEED_KEYS", "reference_pressure", "fast_speed", "failure_speed", "apply_speed_preset"]


# speed.preset = "fast" replaces the scenario's wall speeds and time step by the values of three criteria. The
# criteria are dimensionless, so they carry over to other materials, sizes and boxes; their values live here only
# (the scenario's [speed] keys default to them). Each value is the largest that met the acceptance bounds of the
# convergence study (bench/studies/convergence.py) on both paper specimens, poly and mono, against their paper-rate runs:
# E and nu within 2 %, the transition density D_1 within 0.005, the coordination number Z after bonding within 1 %.
FAST_CRITERIA = {
    # largest inertial number I of the compaction's wall motion at the reference pressure (GDR MiDi 2004 and
    # da Cruz et al. 2005 put the quasi-static regime at I < ~1e-3): 8e-4 gives walls x10.3 on decks/poly.toml and
    # x13.2 on decks/mono.toml, within the bounds above
    "inertial_number_max": 8.0e-4,
    # the same bound for the end walls of the compression stage (E is read from it: kept lower; x1.5 on poly). The
    # compression rate is the clean test of a rate (same body): x2 the paper's moved E by +0.32 % (poly) and
    # -0.10 % (mono), and this bound lies inside that
    "compression_inertial_number_max": 3.0e-4,
    # stiffness level kappa = k_n / (d p_ref) of the reference pressure: typical overlaps ~ d / kappa, 1e-3 d (the
    # order of material.tangential_overlap_ratio)
    "stiffness_level": 1.0e3,
    # time step as a fraction of the critical step (critical_time_step); 0.3 of sqrt(m/k_n) is Eq. (14)'s beta ~ 5.2:
    # the largest tried that kept every bound above on both specimens (D_1 moved by -0.00004 / -0.0011, Z after
    # bonding by -0.06 / -0.31 %, E by -0.49 / -0.83 %, nu by +0.8 / -0.4 % on poly / mono)
    "dt_fraction": 0.3,
    # a test to failure (fragmentation.breakage = "strength"): the loading walls move slowly enough that the body
    # strains by at most 1/N of a bond's tensile failure strain per elastic wave round trip (failure_speed); measured
    # on the paper's poly specimen: N = 3.4 (the inertial-number speed) moved the strength by +4.4 % against N = 6.9
    "failure_round_trips": 16.0,
}


def reference_pressure(s: dict) -> float:
    """p_ref [Pa] of the speed criteria: stiffness_level_pressure for two mean-size particles (Eq. 9 with
    R_ij = R_mean / 2, d = 2 R_mean) at the scenario's speed.stiffness_level."""
    m, r = s["material"], mean_radius(s)
    kn = float(physics.normal_stiffness(m["youngs_modulus"], m["poisson_ratio"], r / 2.0))
    return physics.stiffness_level_pressure(kn, 2.0 * r, s["speed"]["stiffness_level"])


def fast_speed(s: dict, specimen_length: float) -> dict:
    """The numbers of speed.preset = "fast" for a validated scenario (read-only).

    - compaction: all wall speeds scaled by one factor (the loading path, i.e. the wall positions against the
      travelled distance, is unchanged) so that the fastest axis' strain rate 2 v / L has inertial number
      speed.inertial_number_max at p_ref (reference_pressure); the stage's time (or max_time) scaled by 1/factor,
      so the walls travel as far as in the scenario;
    - compression: the end-wall speed whose strain rate 2 v / L_specimen has inertial number
      speed.compression_inertial_number_max at p_ref; `specimen_length` [m] is the body's length before it;
    - time step: speed.dt_fraction x scenario_critical_time_step of the smallest particle (bonds and contacts in
      parallel when fragmentation.contacts = "keep").
    Returns the scenario's and the resolved values and the inertial numbers of both.
    """
    sp, m, c, box = s["speed"], s["material"], s["compaction"], s["box"]
    d, rho, p_ref = 2.0 * mean_radius(s), m["density"], reference_pressure(s)
    rates = [physics.wall_strain_rate(v, box[a]) for a, v in zip("xyz", c["wall_velocity"])]
    rate_max = physics.strain_rate_for_inertial_number(sp["inertial_number_max"], d, rho, p_ref)
    factor = rate_max / max(rates)
    v_comp = 0.5 * specimen_length * physics.strain_rate_for_inertial_number(sp["compression_inertial_number_max"], d, rho,
                                                                     p_ref)
    failure = failure_speed(s) if s["fragmentation"]["breakage"] == "strength" else None
    if failure is not None and failure["wall_velocity"] < v_comp:
        v_comp = failure["wall_velocity"]
    dt = sp["dt_fraction"] * physics.scenario_critical_time_step(s, smallest_radius(s))   # 2 springs with contacts kept
    return {
        "reference_pressure_Pa": p_ref, "mean_diameter_m": d,
        "compaction_speed_factor": factor,
        "compaction_wall_velocity": [v * factor for v in c["wall_velocity"]],
        "compaction_time": c["time"] / factor, "compaction_max_time": c["max_time"] / factor,
        "compaction_inertial_number": {"scenario": physics.inertial_number(max(rates), d, rho, p_ref),
                                       "fast": physics.inertial_number(rate_max, d, rho, p_ref)},
        "compression_wall_velocity": v_comp,
        "compression_inertial_number": {
            "scenario": physics.inertial_number(physics.wall_strain_rate(s["compression"]["wall_velocity"], specimen_length),
                                        d, rho, p_ref),
            "fast": sp["compression_inertial_number_max"]},
        "compression_failure_cap": failure,
        "dt_s": dt,
    }


def failure_speed(s: dict) -> dict:
    """The end-wall speed [m/s] of a quasi-static test to failure (fragmentation.breakage = "strength").

    Each end moves at v, so the body's axial strain grows by 4 v / c during one round trip 2 L / c of an elastic wave
    along it (L cancels), with c = sqrt(E / rho) [m/s] the particles' wave speed (an upper bound of the body's: the
    measured stress steps of the paper's poly specimen repeat every 4 v / c of strain with it). The strain at which a
    bond between two mean particles (R) breaks in tension is eps_b = f_rc / (k_n 2R) with f_rc = sigma_t pi (lambda R)^2
    and k_n = 2/3 E/(1 - nu^2) R/2 (Eq. 9): eps_b = 1.5 pi lambda^2 (1 - nu^2) sigma_t / E [-]. Asking for at least
    N = speed.failure_round_trips round trips per eps_b gives v = eps_b c / (4 N). E is the bonds' (E_b,
    physics.bond_youngs_modulus)."""
    m, f = s["material"], s["fragmentation"]
    e_b = physics.bond_youngs_modulus(s)        # the bonds' E (material.youngs_modulus unless set apart)
    c = (e_b / m["density"]) ** 0.5
    eps_b = 1.5 * math.pi * f["bond_radius_ratio"] ** 2 * (1.0 - m["poisson_ratio"] ** 2) \
        * f["bond_tensile_strength"] / e_b
    n = s["speed"]["failure_round_trips"]
    return {"wave_speed_m_per_s": c, "bond_failure_strain": eps_b, "round_trips": n,
            "wall_velocity": eps_b * c / (4.0 * n)}


SPEED_KEYS = (("compaction", "wall_velocity"), ("compaction", "time"), ("compaction", "max_time"),
              ("compression", "wall_velocity"), ("timestep", "dt"), ("output", "thermo_interval"))


def apply_speed_preset(s: dict) -> None:
    """Resolve speed.preset in a validated scenario (in place); "paper" keeps the scenario's own rates.

    "fast" sets the keys of SPEED_KEYS to the values of fast_speed. output.thermo_interval is scaled by
    dt_scenario / dt_fast, so that every stage keeps its thermo rows per second of simulated time (poly: 1000 ->
    263 steps; 216 compaction rows, a density step of ~8e-4 at D_1), except with compaction.stop = "pressure" (the
    deck checks the pressure in runs of that many steps). Keeping the rows per unit of wall travel instead (the
    former rule: every 25 steps on poly) doubled the engine's time on 2 ranks (a thermo row cost ~6 ms there);
    thermo rows do not change the dynamics. The scenario's own values are kept in
    s["speed_resolution"]["given"] (scenario.dumps_scenario writes
    those, so a resolved scenario.toml resolves to the same numbers again) and the numbers in
    s["speed_resolution"]["fast"].
    """
    if s["speed"]["preset"] == "paper":
        s["speed_resolution"] = {"preset": "paper"}
        return
    given = {f"{sec}.{key}": s[sec][key] for sec, key in SPEED_KEYS}
    travel_z = s["compaction"]["wall_velocity"][2] * compaction_duration_upper_bound(s)
    fast = fast_speed(s, s["box"]["z"] - 2.0 * travel_z)
    dt_ratio = fast["dt_s"] / stage_time_step(s)
    # stop = "pressure" runs the deck in chunks of thermo_interval steps (one `run` each): kept as given there
    fast["thermo_interval"] = (s["output"]["thermo_interval"] if s["compaction"]["stop"] == "pressure" else
                               max(1, int(round(s["output"]["thermo_interval"] / dt_ratio))))
    s["compaction"]["wall_velocity"] = fast["compaction_wall_velocity"]
    s["compaction"]["time"] = fast["compaction_time"]
    s["compaction"]["max_time"] = fast["compaction_max_time"]
    s["compression"]["wall_velocity"] = fast["compression_wall_velocity"]
    s["timestep"]["dt"] = fast["dt_s"]
    s["output"]["thermo_interval"] = fast["thermo_interval"]
    s["speed_resolution"] = {"preset": s["speed"]["preset"], "given": given, "fast": fast,
                             "criteria": {k: s["speed"][k] for k in FAST_CRITERIA}}
