"""Drawing the gallery's own figures (deformation, coupled against simplified wall, convergence)."""
from __future__ import annotations

import numpy as np

from beadflow.maps.gallery import BENDING_T, DEFORMATION_CASES
from beadflow.maps.plot_curves import figure_relative_error
from beadflow.model import asymptotics
from beadflow.model.result import STRAIN_LIMIT
from beadflow.plotting import new_figure, subplots


def figure_deformation(data: dict):
    """Panels (a)-(c): the deformed bed coloured by eps_zz with streamlines, and phi_0 and |u_z| beside it;
    (d) chi(z) for several T."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig = new_figure(figsize=(12, 9.6))
    gs = fig.add_gridspec(2, 7, width_ratios=[1.1, 1, 1, 0.35, 1.1, 1, 1], wspace=0.45, hspace=0.35,
                          left=0.06, right=0.98, top=0.93, bottom=0.15)
    r = data["cases"]
    z = np.asarray(r.z)
    norm = Normalize(vmin=-STRAIN_LIMIT, vmax=0.0)
    cmap = colormaps["viridis"]
    slots = [(0, 0), (0, 4), (1, 0)]
    for k, (row, col) in enumerate(slots):
        P, S, L = DEFORMATION_CASES[k]
        chi, Dz, eps = (np.asarray(r.profiles[n][k]) for n in ("chi", "D_z", "eps_zz"))
        phi, uz = np.asarray(r.profiles["phi"][k]), np.asarray(r.profiles["u_z"][k])
        Z = z + Dz
        R = 1.0 + chi
        ax = fig.add_subplot(gs[row, col])
        xi = np.linspace(-1.0, 1.0, 41)
        ax.pcolormesh(R[:, None] * xi[None, :], np.repeat(Z[:, None], xi.size, axis=1),
                      np.repeat(eps[:, None], xi.size, axis=1), shading="gouraud", cmap=cmap, norm=norm,
                      rasterized=True)
        for c in np.linspace(-0.8, 0.8, 7):
            ax.plot(c * R, Z, color="0.6", lw=0.7)
        ax.plot(R, Z, "k", lw=1.0)
        ax.plot(-R, Z, "k", lw=1.0)
        ax.set_xlim(-1.25, 1.25)
        ax.set_ylim(0.0, 1.0)
        ax.set_xlabel(r"$r/r_0$")
        ax.set_ylabel(r"height $z + D_z$")
        ax.set_title(f"({'abc'[k]}) P={P:g}, S={S:g}, L={L:g}", fontsize=9, loc="left")
        ax1 = fig.add_subplot(gs[row, col + 1], sharey=ax)
        ax1.plot(phi, Z, "C0", lw=1.5)
        if L == 0:
            ax1.plot(asymptotics.phi_asymptotic(z, P, S, data["T"], data["Phi"]), Z, "k:", lw=1.3)
        ax1.set_xlabel(r"$\phi_0$")
        ax1.tick_params(labelleft=False)
        ax2 = fig.add_subplot(gs[row, col + 2], sharey=ax)
        ax2.plot(uz, Z, "C3", lw=1.5)
        ax2.set_xlabel(r"$|u_z|$")
        ax2.tick_params(labelleft=False)
        ax2.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    sm = ScalarMappable(norm=norm, cmap=cmap)
    cax = fig.add_axes([0.06, 0.055, 0.36, 0.014])
    fig.colorbar(sm, cax=cax, orientation="horizontal", label=r"axial strain $\varepsilon_{zz}$ in (a)-(c)")
    ax = fig.add_subplot(gs[1, 4:])
    b = data["bending"]
    for k, T in enumerate(BENDING_T):
        ax.plot(np.asarray(b.z), np.asarray(b.profiles["chi"][k]), lw=1.4, label=f"T = {T:g}")
    ax.set_xlabel("z")
    ax.set_ylabel(r"$\chi(z)$")
    P, S, L = DEFORMATION_CASES[1]
    ax.set_title(f"(d) radial displacement at P={P:g}, S={S:g}, L={L:g}", fontsize=9, loc="left")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.25)
    fig.suptitle(f"Deformation and profiles (T = {data['T']:g} in a-c, Phi = {data['Phi']:g}); dotted: asymptotic "
                 "porosity", fontsize=10)
    return fig


def figure_coupled_error(df):
    """Relative difference between the coupled and the simplified membrane against P, one curve per S."""
    return figure_relative_error(df[df.status_coupled == "ok"], "rel_error", ylabel=r"$|Q_0^f - Q_0^a| / Q_0^f$",
                                        title="Coupled against simplified membrane, up to max strain 0.2")


def figure_convergence(data: list):
    """Errors against resolution for both convergence cases, with reference slopes."""
    fig, axes = subplots(1, 2, figsize=(12, 4.8), layout="constrained")
    for ax, d, tag in zip(axes, data, "ab"):
        fd, kc = d["fd"], d["kirchhoff"]
        ax.loglog(fd[:, 0], fd[:, 1], "-o", color="tab:blue", ms=4, label=r"newton-fd, $\|\phi\|_\infty$ error")
        ax.loglog(fd[:, 0], fd[:, 2], "-s", color="tab:red", ms=4, label=r"newton-fd, $\|\phi\|_2$ error")
        ax.loglog(fd[:, 0], fd[:, 3], "--^", color="tab:purple", ms=4, label="newton-fd, Q error")
        ax.loglog(kc[:, 0] + 1, np.maximum(kc[:, 3], 1e-17), "-D", color="k", ms=4,
                  label="kirchhoff (N + 1 nodes), Q error")
        M = fd[:, 0]
        for order, ls in ((2, ":"), (1, "-."), (0.5, (0, (6, 2, 1, 2, 1, 2)))):
            ax.loglog(M, fd[0, 2] * (M / M[0]) ** -order, color="0.5", ls=ls, lw=0.9,
                      label=f"slope -{order:g}")
        ax.set_xlabel("resolution (grid points M, Chebyshev nodes N + 1)")
        ax.set_ylabel("relative error")
        ax.set_ylim(1e-17, 1.0)
        ax.set_title(f"({tag}) S = {d['S']:g}, P = {d['P']:g}, L = 0, T = {d['T']:g}, Phi = {d['Phi']:g}", fontsize=9)
        ax.grid(True, which="major", alpha=0.25)
        ax.legend(fontsize=7, loc="lower right")
    return fig

