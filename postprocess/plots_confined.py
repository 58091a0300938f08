"""The confined compression's figures (postprocess.confined): the deviatoric stress and the volumetric strain
against the axial strain, and the servo's relative error on each side wall through the stage."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from demspec.layout import SIDE_WALLS  # noqa: E402


def fig_confined(res: dict, path: Path) -> Path:
    """q = sigma_1 - sigma_3 and eps_v against eps_a, the E fit marked."""
    t, mod = res["table"], res["mod"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    a1.plot(t["axial_strain"] * 100, t["deviator_Pa"] / 1e6, ".-", ms=3, label="q = sigma_1 - sigma_3")
    if mod and mod.get("E_Pa") is not None:
        sel = t["in_fit"].to_numpy(bool)
        x = t["axial_strain"].to_numpy()[sel]
        a1.plot(x * 100, (mod["E_Pa"] * x + mod["intercept_Pa"]) / 1e6, "r-",
                label=f"E = {mod['E_Pa'] / 1e9:.4g} GPa (fit window)")
    a1.set_xlabel("axial strain [%]")
    a1.set_ylabel("deviatoric stress q [MPa]")
    a1.set_title(f"confined compression, sigma_3 = {res['sigma3'] / 1e6:.4g} MPa")
    a1.legend(fontsize=8)
    a2.plot(t["axial_strain"] * 100, t["volumetric_strain"] * 100, ".-", ms=3, label="eps_v (compaction > 0)")
    a2.plot(t["axial_strain"] * 100, t["lateral_strain"] * 100, ".-", ms=3, label="eps_lat (expansion > 0)")
    a2.set_xlabel("axial strain [%]")
    a2.set_ylabel("strain [%]")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_servo(res: dict, path: Path) -> Path | None:
    """Each side wall's (sigma_w - sigma_3) / sigma_3 through the consolidation and the loading (goal +-2 %)."""
    if res["sigma3"] <= 0:
        return None
    th, s3 = res["thermo"], res["sigma3"]
    fig, ax = plt.subplots(figsize=(8, 4))
    for w in SIDE_WALLS:
        u, v = [a for a in "xyz" if a != w[0]]
        area = ((th[f"wall_{u}hi_position_m"] - th[f"wall_{u}lo_position_m"])
                * (th[f"wall_{v}hi_position_m"] - th[f"wall_{v}lo_position_m"]))
        ax.plot(th["step"], (th[f"wall_{w}_force_N"].abs() / area / s3 - 1.0) * 100, lw=1, label=w)
    start = res["reference"]["loading_step"]
    ax.axvline(start, color="k", ls=":", lw=1, label="loading starts")
    for y in (-2, 2):
        ax.axhline(y, color="r", ls="--", lw=0.8)
    hold = res["hold"]
    ax.set_ylim(-10, 10)
    ax.set_xlabel("step")
    ax.set_ylabel("(sigma_w - sigma_3) / sigma_3 [%]")
    ax.set_title(f"servo: largest |error| after consolidation {hold['max'] * 100:.3g} % ({hold['wall']})")
    ax.legend(fontsize=8, ncol=5)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figures(res: dict, pdir: Path) -> dict:
    """{key: callable} for the pipeline's figure loop."""
    return {"fig_confined": lambda: fig_confined(res, pdir / "fig_confined.png"),
            "fig_servo": lambda: fig_servo(res, pdir / "fig_servo.png")}
