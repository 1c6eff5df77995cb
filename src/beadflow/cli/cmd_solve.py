"""``beadflow solve``: one steady solve of the reduced model from the command line."""
from __future__ import annotations

import json
from pathlib import Path

import typer

from beadflow.cli import command
from beadflow.model.options import OPTIONS


@command("solve", help="Solve the steady reduced model at one point (dimensionless groups P, L, S, T, Phi).")
def solve_cmd(
    P: float = typer.Option(..., "--P", help="Imposed pressure drop over the skeleton modulus, P*/E_s."),
    S: float = typer.Option(None, "--S", help="Membrane/skeleton stiffness ratio E_b t_w/(E_s r0); not needed for --wall rigid."),
    T: float = typer.Option(1e-4, "--T", help="Bending parameter eps^4 (t_w/r0)^2 / (12 (1 - nu_b^2))."),
    L: float = typer.Option(0.0, "--L", help="Gravity group rho g l0 / E_s."),
    Phi: float = typer.Option(0.05, "--Phi", help="Reference porosity, 0 < Phi < 1."),
    wall: str = typer.Option("membrane", "--wall", help="Wall model: " + ", ".join(OPTIONS["wall"][1]) + "."),
    method: str = typer.Option("kirchhoff", "--method", help="Solution method: " + ", ".join(OPTIONS["method"][1]) + "."),
    rtol: float = typer.Option(None, "--rtol", help="Requested relative accuracy of Q (default 1e-8; newton-fd: grid tolerance 1e-4)."),
    gravity: str = typer.Option("on", "--gravity", help="Gravity effect: on or off (off drops L)."),
    bending: str = typer.Option("on", "--bending", help="Membrane bending: on, or off for the T -> 0 limit."),
    chi_form: str = typer.Option("auto", "--chi-form", help="Membrane layers: auto, exact or boundary-layer (the paper's)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of the readable summary."),
    profile: Path = typer.Option(None, "--profile", help="Write the profiles z, phi, chi, p, D_z, u_z, eps_zz to this CSV file."),
):
    """Solve, print the flow rate and its diagnostics, and optionally save the profiles."""
    from beadflow.model.solve import solve

    r = solve(P, L=L, S=S, T=T, Phi=Phi, wall=wall, method=method, rtol=rtol, gravity=gravity, bending=bending,
              chi_form=chi_form, profiles=True)
    edge = _edge(r, S, T, Phi, L, wall, gravity, bending)
    if profile is not None:
        from beadflow.fileio import write_text
        from beadflow.results_io import profile_table

        write_text(profile, profile_table(r).to_csv(index=False, float_format="%.17g"))
    if as_json:
        typer.echo(json.dumps({**r.to_dict(), **edge}, allow_nan=False))
    else:
        typer.echo(r.summary())
        if edge:
            typer.echo(f"edge of existence: P* = {edge['P_edge']:.10g} at this L; P/P* = {edge['P_over_edge']:.6g}")
        if profile is not None:
            typer.echo(f"profiles written to {profile}")


def _edge(r, S, T, Phi, L, wall, gravity, bending) -> dict:
    """Distance to the edge of existence (membrane or coupled wall with bending): ``P_edge``, ``P_over_edge``."""
    if wall not in ("membrane", "coupled") or bending != "on" or S is None:
        return {}
    from beadflow.model.existence import existence_limit

    e = existence_limit(S, T, Phi, L=0.0 if gravity == "off" else L, wall=wall, rtol=1e-8)
    if not e.converged:
        return {}
    return {"P_edge": float(e.P), "P_over_edge": float(r.P / e.P) if e.P > 0 else None}
