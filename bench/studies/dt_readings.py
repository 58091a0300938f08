"""Which reading of Eq. (14), if any, gives the paper's time steps (0.295 us mono, 0.143 us poly)?

Eq. (14): dt = pi / (2 beta) sqrt(m / k_n) with k_n from Eq. (9), k_n = 2/3 E / (1 - nu^2) R_ij, beta = 20, for the
smallest particle ("d = 1.9 mm" mono, "d_min = 0.918 mm" poly). Our reading (sizes are radii, R_ij = R/2 of two
equal spheres, m the particle mass) gives 0.218 us and 0.1058 us: the paper's values are 1.353x and 1.351x ours.
This scan tries every combination of the ambiguous choices below and prints the best ones with their relative
errors on both specimens. Run: .venv/bin/python -m bench.studies.dt_readings
"""
from __future__ import annotations

import itertools
import math

RHO, E, NU, BETA = 2300.0, 13.0e9, 0.2, 20.0  # Table 1, Section 4
G = E / (2 * (1 + NU))
PAPER = {"mono": (0.0019, 0.295e-6), "poly": (0.000918, 0.143e-6)}  # (stated size [m], stated dt [s])

LENGTH = {"size is a radius": 1.0, "size is a diameter": 0.5}
REDUCED_RADIUS = {"R_ij = R/2": 0.5, "R_ij = R": 1.0, "R_ij = 2R": 2.0}
MASS = {"m": 1.0, "m/2 (reduced)": 0.5, "2m": 2.0}
MODULUS = {"E/(1-nu^2)": E / (1 - NU ** 2), "E": E, "E/(2(1-nu^2))": E / (2 * (1 - NU ** 2)), "G": G,
           "E/(1-nu)": E / (1 - NU)}
PREFACTOR = {"2/3": 2 / 3, "1": 1.0, "4/3": 4 / 3}
STEP = {"pi/(2 beta)": math.pi / (2 * BETA), "pi/beta": math.pi / BETA, "2 pi/beta": 2 * math.pi / BETA,
        "1/beta": 1 / BETA}


def time_step(size, length, rij, mass, modulus, prefactor, step) -> float:
    radius = size * length
    m = RHO * 4.0 / 3.0 * math.pi * radius ** 3 * mass
    k = prefactor * modulus * radius * rij  # Eq. (9) with the chosen reading
    return step * math.sqrt(m / k)  # Eq. (14)


def scan():
    rows = []
    for combo in itertools.product(LENGTH.items(), REDUCED_RADIUS.items(), MASS.items(), MODULUS.items(),
                                   PREFACTOR.items(), STEP.items()):
        errors = {name: time_step(size, *(v for _, v in combo)) / dt - 1 for name, (size, dt) in PAPER.items()}
        rows.append((max(abs(e) for e in errors.values()), [k for k, _ in combo], errors))
    rows.sort(key=lambda r: r[0])
    return rows


def main():
    rows = scan()
    ours = {n: time_step(s, 1.0, 0.5, 1.0, E / (1 - NU ** 2), 2 / 3, math.pi / (2 * BETA)) for n, (s, _) in PAPER.items()}
    for name, (size, dt) in PAPER.items():
        print(f"{name}: ours {ours[name] * 1e6:.4f} us, paper {dt * 1e6:.3f} us, ratio {dt / ours[name]:.4f}")
    print(f"{len(rows)} readings tried; the best (largest relative error over both specimens first):")
    for worst, names, errors in rows[:6]:
        print(f"  {100 * worst:5.2f} %  " + ", ".join(names) + "  ("
              + ", ".join(f"{k} {100 * v:+.2f} %" for k, v in errors.items()) + ")")
    exact = [r for r in rows if r[0] < 0.01]
    print(f"readings within 1 % on both specimens: {len(exact)}")


if __name__ == "__main__":
    main()
