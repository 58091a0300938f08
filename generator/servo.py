"""The servo walls of the confined compression (test.kind = "confined_compression"; docs/confined.md): the gains
from the specimen's stiffness, the consolidation criterion and the stage's length. SI units throughout.

The law, the same in both engines: each servo wall moves along its inward normal at

    v = K_v [ e + (1 / T_i) integral(e dt) ],   e = sigma_t - sigma_w                               (S1)

sigma_w = |F_w| / A_w [Pa] the wall's measured normal stress (compressive positive), A_w its current face area from
the walls' positions, sigma_t = test.confining_stress. LIGGGHTS 3.8 (mesh/surface/stress/servo, ctrlPV force) takes
the target FORCE sigma_t A_w as an equal-style variable (updated every step as the body shortens) and moves at
v = vel_max (kp e_F + ki integral(e_F dt)) / |F_t|, e_F = F_t - |F_w|, so kp = K_v sigma_t / vel_max and
ki = kp / T_i give (S1). LAMMPS: `fix controller` (every step, alpha = K_v, kp = 1, ki = 1 / T_i [1/s]) integrates
the wall's inward displacement, an internal variable that moves its `region plane`.

The gains come from the body's stiffness, not from the scenario. E_est along axis a is the bonded network's
upper-bound modulus

    E_est,a = (1 / V) sum_b k_b (dx_b,a)^2          [Pa]                                                   (S0)

over the bonds b (stiffness k_b [N/m] of Eq. 9, dx_b,a the a-component of the bond vector at the stabilised state,
V the body's volume): the affine (Voigt) estimate with every bond carrying its full stiffness along its length and,
at most, as much across it (k_t <= k_n), so no real body of these bonds is stiffer; doubled with
fragmentation.contacts = "keep" (a contact beside each bond). It is capped at material.youngs_modulus times the
same factor; without the bonds (a deck rendered alone) E_est = material.youngs_modulus.

    k_sigma = E_est / a                   stress per unit displacement of one wall, body of width a [m]  (S2)
    t_w     = a / sqrt(E_est / rho_b)     one P-wave transit across the body, rho_b = rho phi [kg/m^3]  (S3)
    tau_s   = SERVO_TIME_FACTOR t_w       the servo's time constant (the body follows quasi-statically) (S4)
    K_v     = 1 / (k_sigma tau_s) = a / (E_est tau_s)     [m / (s Pa)]                                  (S5)
    T_i     = SERVO_INTEGRAL_FACTOR tau_s                                                                (S6)

The body is at most as stiff as E_est (E_body <= E_est), so the real loop is slower than tau_s, never faster (a stable
over-estimate). The closed loop of (S1) on a body of stiffness
E_body / a has the damping ratio zeta = 1/2 sqrt(T_i / tau) with tau = tau_s E_est / E_body: T_i = 4 tau_s gives
zeta = sqrt(E_body / E_est), critical for E_body = E_est and 0.45 at E_body = E_est / 5. The integral part removes
the steady error of a wall that must follow a moving face (the Poisson expansion in the loading: a proportional
servo alone would lag by v_face / K_v). Per step the wall corrects the fraction dt / tau_s of the error seen through
k_sigma; SERVO_STEP_FRACTION_MAX bounds it.

What the servo cannot hold: at the start of the loading each side face starts to move outwards at
v_f = nu eps_dot a / 2 (eps_dot the axial strain rate, both end walls: 2 v / L). A proportional servo would lag by
v_f / K_v; the integral part removes that lag over ~T_i, and the largest error left is a fraction of it:

    e_lag = SERVO_LAG_PEAK nu eps_dot E_est tau_s / (2 sigma_3)      relative to sigma_3                    (S7)

(SERVO_LAG_PEAK from a first-order model of the loop, 0.5-0.6 for E_body / E_est = 0.2-0.33). The servo's 2 % goal
needs sigma_3 >= SERVO_LAG_PEAK nu eps_dot E_est tau_s / (2 x 0.02); the deck header states e_lag.
"""
from __future__ import annotations

import math

#: tau_s / t_w (S4): four transits across the body per servo time constant
SERVO_TIME_FACTOR = 4.0
#: T_i / tau_s (S6)
SERVO_INTEGRAL_FACTOR = 4.0
#: dt / tau_s above this: the body is too small for its time step to be servo-held (a ValueError names it)
SERVO_STEP_FRACTION_MAX = 0.1
#: the consolidation ends when every servo wall's stress is within this fraction of sigma_3 ...
CONSOLIDATION_TOLERANCE = 0.01
#: ... and the kinetic energy is below this fraction of the elastic energy W_3 = 3 sigma_3^2 V / (2 E_est)
CONSOLIDATION_KE_FRACTION = 0.01
#: ... checked every output.thermo_interval steps, at most this many time constants tau_s of the widest wall pair
#: computed with E_est = material.youngs_modulus (the same cap before the run, consolidation_cap_time; the network's
#: E_est (S0) is lower and its tau_s longer, by sqrt(E / E_est,a): ~1.3 on a cubic lattice, ~2.3 on the poly body)
CONSOLIDATION_TAU_CAP = 100.0


def network_modulus(delta, stiffness, volume: float) -> list[float]:
    """(S0): E_est along x, y, z [Pa] of a bonded network: sum_b k_b dx_b,a^2 / V. delta (n_bonds x 3) [m] the bond
    vectors, stiffness (n_bonds) [N/m], volume [m^3] the body's."""
    import numpy as np

    d = np.asarray(delta, dtype=float).reshape(-1, 3)
    k = np.asarray(stiffness, dtype=float)
    if volume <= 0:
        raise ValueError(f"network modulus needs a positive volume ({volume:g} m^3)")
    return [float(v) for v in (k[:, None] * d ** 2).sum(axis=0) / volume]


def servo_gains(youngs_modulus: float, density: float, solid_fraction: float, width: float, dt: float) -> dict:
    """The gains of (S1) for a wall pair across a body of width `width` [m] (docs/confined.md, Eqs. S2-S6):
    {k_sigma_Pa_per_m, t_wave_s, tau_s, K_v_m_per_s_Pa, T_i_s, step_fraction}."""
    if width <= 0 or youngs_modulus <= 0 or density <= 0 or not 0 < solid_fraction <= 1 or dt <= 0:
        raise ValueError(f"servo gains need positive E, rho, width, dt and a solid fraction in (0, 1] "
                         f"(E {youngs_modulus:g}, rho {density:g}, phi {solid_fraction:g}, a {width:g}, dt {dt:g})")
    k_sigma = youngs_modulus / width                                          # (S2)
    t_wave = width / math.sqrt(youngs_modulus / (density * solid_fraction))   # (S3)
    tau = SERVO_TIME_FACTOR * t_wave                                          # (S4)
    k_v = 1.0 / (k_sigma * tau)                                               # (S5)
    return {"k_sigma_Pa_per_m": k_sigma, "t_wave_s": t_wave, "tau_s": tau, "K_v_m_per_s_Pa": k_v,
            "T_i_s": SERVO_INTEGRAL_FACTOR * tau, "step_fraction": dt / tau}


#: the largest error after a step in the face's velocity as a fraction of the proportional lag (S7)
SERVO_LAG_PEAK = 0.6

# ---- the consolidation: a proportional servo on a ramped target (no overshoot) ------------------------------------
#
#     sigma_t(n) = sigma_3 min(1, (n + n_c) / n_r),   n_r = CONSOLIDATION_RAMP_FACTOR tau_max / dt          (S8)
#
# n the step, n_c the consolidation's check interval (the target starts at one check's worth, never 0: LIGGGHTS
# refuses a zero target force), tau_max the largest tau_s (S4) of the six walls (the end walls': the body's length),
# the same ramp for all six walls (an isotropic consolidation). In the consolidation the servo is proportional only
# (T_i = infinity): a first-order loop on a body of stiffness E_body / a follows the ramp with the lag
# sigma_3 tau / T_r (tau = tau_s E_est / E_body, T_r = n_r dt) and, once the ramp ends, approaches sigma_3 as
# exp(-t / tau) from below: no overshoot (a PI servo's integral must pay back the ramp's lag area by an overshoot of
# comparable size: 13-26 % for E_body / E_est = 0.3-0.5 even on a ramp of 10 tau_s). The walls move at most at
# a sigma_3 / (E_body T_r): a strain rate of sigma_3 / (E_body T_r), T_r = 40 P-wave transits of the body's length.
# The integral part (S6) starts with the loading, from a consolidated body at rest (e ~ 0, an empty integral).

#: T_r / tau_max (S8)
CONSOLIDATION_RAMP_FACTOR = 10.0


def consolidation_ramp_steps(tau_max: float, dt: float) -> int:
    """n_r of (S8) [steps]: CONSOLIDATION_RAMP_FACTOR tau_max [s] / dt [s]."""
    return max(1, int(math.ceil(CONSOLIDATION_RAMP_FACTOR * tau_max / dt)))


# ---- the loading: the axial walls slowed while the servo lags (LAMMPS) ---------------------------------------------
#
#     v_a = v_0 s,   tau_f ds/dt = s(e) - s,   s(e) = min(1, max(0, (e_stop - e) / (e_stop - e_free))),
#     e = max_w |<e_w>|,   T_i d<e_w>/dt = e_w - <e_w>                                                     (S9)
#
# v_0 = compression.wall_velocity, e_w = (sigma_w - sigma_3) / sigma_3 the servo error of side wall w (every step),
# <e_w> its mean over the servo's integral time T_i (S6): the wall stress of a breaking body rings faster than the
# servo's band (stress waves from the breaks), which no servo removes and which must not halt the loading (on the
# paper's poly past its peak the instantaneous error rang at 1-3 % with no bond breaking, and held the loading at a
# fifth of its speed).
# A face that moves at v_f needs the error v_f / K_v to drive the servo's proportional part; the integral part
# removes it for a face moving at a steady speed (S7), but a body that yields dilates ever faster (its lateral
# strain rate grew from nu to 1.7 times the axial rate at the peaks of the paper's poly, and the errors reached 5-20 %
# of sigma_3). The face's speed follows the axial strain rate (the damage that dilates the body grows with the axial
# strain), so (S9) slows the axial walls in proportion to the servo's error: at full speed while e <= e_free, halted
# at e >= e_stop, and the body's lateral strain rate drops with them until the servo has caught up. This is the
# servo-coupled loading rate that PFC's and YADE's triaxial tests have in effect (their walls move per cycle by the
# stress error over the wall's stiffness and the axial strain rate is chosen small enough for the servo to follow);
# here the rate follows from the measured error, not from a rate chosen per scenario. The axial travel is integrated
# from v_a every step; the loading ends at compression.final_strain of travel (or the post-peak stop) and lasts at
# most LOADING_TIME_CAP times its full-speed duration.

#: e_free of (S9): below it the axial walls move at full speed (a quarter of the 2 % goal)
LOADING_ERROR_FREE = 0.005
#: e_stop of (S9): at it the axial walls halt (three quarters of the 2 % goal)
LOADING_ERROR_STOP = 0.015
#: tau_f / tau_s of the end walls: s follows s(e) through a first-order lag of tau_f, from 0 at the start of the
#: loading (switching the axial walls between full speed and rest within a few steps rings the body along its length,
#: a wave that its Poisson effect carries to the side walls: on an elastic lattice that doubled the servo's error)
LOADING_RATE_FILTER = 1.0
#: the loading's steps at most this many times its full-speed duration (final_strain at compression.wall_velocity)
LOADING_TIME_CAP = 4.0


# ---- the loading: the side walls follow their outer particle layer (LAMMPS) -----------------------------------------
#
#     v_w = v_layer,w + K_v [ e + (1 / T_i) integral(e dt) ],
#     v_layer,w = sum_i m_i v_i,n / sum_i m_i   over the held particles with |x_i,a - x_w| < LAYER_BAND_RADII R_max  (S10)
#
# v_i,n the particle's velocity along the wall's inward normal, x_i,a its centre's coordinate along the wall's axis,
# x_w the wall plane, R_max the largest particle radius: the contact layer and the layer behind it. v_layer,w goes
# through a first-order lag of the side wall's tau_s (LAYER_FILTER: the particles' vibration above the servo's band
# is not fed to the wall) and its integral moves the wall beside the servo's own displacement. With (S1) alone the
# wall needs an error to follow a moving face, and the loop runs on the body's stiffness: as bonds break near the
# peak the body softens (tau = tau_s E_est / E_body grows), the PI loop becomes under-damped (zeta =
# sqrt(E_body / E_est)) and all four walls swing together (measured on the paper's breakable poly at 1 MPa: +-2-5 %
# over 4000-8000 steps, the mean lateral stress's error to the peak 4.7 %). A wall that moves with its layer needs
# no error to follow the dilation; the servo then corrects only the contact layer's overlap. What it cannot remove:
# the wall force rings when bonds break next to the face (a few contacts carry the pulse; docs/confined.md).

#: the band around a side wall's plane whose particles' mean velocity the wall follows (S10), in largest radii
LAYER_BAND_RADII = 2.0
#: the first-order lag of v_layer (S10), in the side wall's tau_s
LAYER_FILTER = 1.0


def layer_band(r_max: float) -> float:
    """The half-width [m] of the band of (S10) around a side wall's plane: LAYER_BAND_RADII x the largest radius."""
    return LAYER_BAND_RADII * float(r_max)


def loading_time_factor(s: dict) -> float:
    """The loading's longest duration as a multiple of its full-speed one for scenario `s`: LOADING_TIME_CAP with
    the servo-coupled rate (S9: LAMMPS, sigma_3 > 0), 1 otherwise (the stage lengths before the run use it)."""
    coupled = (s["test"]["kind"] == "confined_compression" and s["test"]["confining_stress"] > 0
               and s["engine"]["name"] == "lammps")
    return LOADING_TIME_CAP if coupled else 1.0


def loading_rate_factor(error: float) -> float:
    """s(e) of (S9) [-]: the axial walls' speed as a fraction of compression.wall_velocity at the servo error e."""
    return min(1.0, max(0.0, (LOADING_ERROR_STOP - error) / (LOADING_ERROR_STOP - LOADING_ERROR_FREE)))


def loading_lag(nu: float, strain_rate: float, youngs_modulus: float, tau_s: float, sigma3: float) -> float:
    """(S7): the expected largest relative servo error at the start of the loading [-] (nu [-], strain rate [1/s],
    E_est [Pa], tau_s [s], sigma_3 [Pa] > 0)."""
    return SERVO_LAG_PEAK * nu * strain_rate * youngs_modulus * tau_s / (2.0 * sigma3)


def consolidation_ke_limit(sigma3: float, volume: float, youngs_modulus: float) -> float:
    """CONSOLIDATION_KE_FRACTION x W_3 [J], W_3 = 3 sigma_3^2 V / (2 E_est): the elastic energy of a body of volume
    V [m^3] and modulus E_est under the hydrostatic stress sigma_3 [Pa] (nu = 0: three uniaxial parts)."""
    return CONSOLIDATION_KE_FRACTION * 3.0 * sigma3 ** 2 * volume / (2.0 * youngs_modulus)


def consolidation_cap_steps(tau_s: float, dt: float) -> int:
    """The consolidation's cap in steps: CONSOLIDATION_TAU_CAP servo time constants."""
    return max(1, int(math.ceil(CONSOLIDATION_TAU_CAP * tau_s / dt)))


def consolidation_cap_time(s: dict, widths) -> float:
    """The consolidation's cap [s] of scenario `s` before the body is known: CONSOLIDATION_TAU_CAP tau_s of its
    widest wall pair (widths [m]: the body's x, y and z extents or their bounds), a solid fraction of 0.6; 0 at
    sigma_3 = 0 (no consolidation)."""
    if s["test"]["kind"] != "confined_compression" or s["test"]["confining_stress"] <= 0:
        return 0.0
    m = s["material"]
    return CONSOLIDATION_TAU_CAP * servo_gains(m["youngs_modulus"], m["density"], 0.6, max(widths), 1.0)["tau_s"]


def estimated_gains(s: dict, width: float, dt: float) -> dict:
    """servo_gains of scenario `s` before the body is known: its width `width` [m], a solid fraction of 0.6."""
    m = s["material"]
    return servo_gains(m["youngs_modulus"], m["density"], 0.6, width, dt)
