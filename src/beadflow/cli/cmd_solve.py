"""``beadflow solve``: one steady solve of the reduced model from the command line."""
from __future__ import annotations

from pathlib import Path

from beadflow.cli import Option, command, echo
from beadflow.model.options import OPTIONS


@command("solve", help="Solve the steady reduced model at one point (dimensionless groups P, L, S, T, Phi).")
def solve_cmd(
    P: float = Option(..., "--P", help="Imposed pressure drop over the skeleton modulus, P*/E_s."),
    S: float = Option(None, "--S", help="Membrane/skeleton stiffness ratio E_b t_w/(E_s r0); not needed for --wall rigid."),
    T: float = Option(1e-4, "--T", help="Bending parameter eps^4 (t_w/r0)^2 / (12 (1 - nu_b^2))."),
    L: float = Option(0.0, "--L", help="Gravity group rho g l0 / E_s."),
    Phi: float = Option(0.05, "--Phi", help="Reference porosity, 0 < Phi < 1."),
    wall: str = Option("membrane", "--wall", help="Wall model: " + ", ".join(OPTIONS["wall"][1]) + "."),
    method: str = Option("kirchhoff", "--method", help="Solution method: " + ", ".join(OPTIONS["method"][1]) + "."),
    rtol: float = Option(None, "--rtol", help="Requested relative accuracy of Q (default 1e-8; newton-fd: grid tolerance 1e-4)."),
    gravity: str = Option("on", "--gravity", help="Gravity effect: on or off (off drops L)."),
    bending: str = Option("on", "--bending", help="Membrane bending: on, or off for the T -> 0 limit."),
    chi_form: str = Option("auto", "--chi-form", help="Membrane layers: auto, exact or boundary-layer (the paper's)."),
    elastic_law: str = Option("mackenzie", "--elastic-law", help="Stiffness law: " + ", ".join(OPTIONS["elastic_law"][1]) + "."),
    permeability_law: str = Option("kozeny-carman", "--permeability-law",
                                   help="Permeability law: " + ", ".join(OPTIONS["permeability_law"][1]) + "."),
    as_json: bool = Option(False, "--json", help="Print one JSON object instead of the readable summary."),
    profile: Path = Option(None, "--profile", help="Write the profiles z, phi, chi, p, D_z, u_z, eps_zz to this CSV file."),
    edge: bool = Option(False, "--edge", help="Locate the edge of existence P* even far from it (by default only "
                                              "above half a lower bound of P*; below, P/P* < 0.5 and its bound is "
                                              "shown)."),
):
    """Solve, print the flow rate and its diagnostics, and optionally save the profiles."""
    from beadflow.model.laws import make_closure
    from beadflow.model.solve import solve

    closure = make_closure(elastic_law, permeability_law)
    if edge:
        closure.refuse("u-form", "locating the edge of existence (--edge)")
    r = solve(P, L=L, S=S, T=T, Phi=Phi, wall=wall, method=method, rtol=rtol, gravity=gravity, bending=bending,
              chi_form=chi_form, elastic_law=elastic_law, permeability_law=permeability_law, profiles=True)
    edge = _edge(r, S, T, Phi, L, wall, gravity, bending, always=edge) if closure.supports("u-form") else {}
    if profile is not None:
        from beadflow.fileio import write_text
        from beadflow.results_io import profile_table

        write_text(profile, profile_table(r).to_csv(index=False, float_format="%.17g"))
    if as_json:
        import json

        echo(json.dumps({**r.to_dict(), **edge}, allow_nan=False))
    else:
        echo(r.summary())
        if "P_edge" in edge:
            echo(f"edge of existence: P* = {edge['P_edge']:.10g} at this L; P/P* = {edge['P_over_edge']:.6g}")
        elif edge:
            echo(f"edge of existence: not located, far from it: P/P* < {edge['P_over_edge_max']:.3g} "
                 "(--edge locates it)")
        if profile is not None:
            echo(f"profiles written to {profile}")


#: Below this fraction of :func:`~beadflow.model.steady.route.edge_lower_bound` the edge is not located
#: (``P/P*`` is then below the fraction).
LOCATE_ABOVE = 0.5


def _edge(r, S, T, Phi, L, wall, gravity, bending, *, always=False) -> dict:
    """Distance to the edge of existence (membrane or coupled wall with bending): ``P_edge`` and
    ``P_over_edge`` where it is located (near it, or ``always``), else ``P_over_edge_max``, a bound."""
    if wall not in ("membrane", "coupled") or bending != "on" or S is None:
        return {}
    L = 0.0 if gravity == "off" else L
    from beadflow.model.steady.route import edge_lower_bound

    below = edge_lower_bound(L, S, wall)
    if not always and r.P < LOCATE_ABOVE * below:
        return {"P_over_edge_max": float(r.P / below)}
    from beadflow.model.existence import existence_limit

    e = existence_limit(S, T, Phi, L=L, wall=wall, rtol=1e-8)
    if not e.converged:
        return {}
    return {"P_edge": float(e.P), "P_over_edge": float(r.P / e.P) if e.P > 0 else None}
