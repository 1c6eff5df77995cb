"""Regime maps, flow-rate curves and the paper's figure gallery.

Each family has three modules: one computes (:mod:`~beadflow.maps.regime`, :mod:`~beadflow.maps.curves`,
:mod:`~beadflow.maps.gallery`), one draws on free-standing figures (``plot_*``) and one writes files
(``write_*``). The names below are the public API.
"""
from __future__ import annotations

from beadflow.maps.curves import (SOFT_S, STIFF_S, TABLE_COLUMNS, chi_profiles, compute_flow_rates,
                                  compute_plateau_error, compute_soft_wall, curve_points, flow_curves)
from beadflow.maps.gallery import GALLERY, Entry, convergence_data, coupled_error_data, deformation_data
from beadflow.maps.plot_curves import (figure_flow_rates, figure_plateau_error, figure_relative_error,
                                       figure_soft_wall, plot_pressure_family, s_colours)
from beadflow.maps.plot_gallery import figure_convergence, figure_coupled_error, figure_deformation
from beadflow.maps.plot_regime import plot_map
from beadflow.maps.regime import CLASSES, COLUMNS, PLANES, Mark, RegimeMap, axis, check_plane, compute_map, scene_mark
from beadflow.maps.write_curves import write_curves
from beadflow.maps.write_gallery import build, write_readme
from beadflow.maps.write_regime import read_table, write_map, write_parquet, write_table

__all__ = [
    "CLASSES", "COLUMNS", "PLANES", "Mark", "RegimeMap", "axis", "check_plane", "compute_map", "scene_mark",
    "plot_map", "read_table", "write_map", "write_parquet", "write_table",
    "SOFT_S", "STIFF_S", "TABLE_COLUMNS", "chi_profiles", "compute_flow_rates", "compute_plateau_error",
    "compute_soft_wall", "curve_points", "flow_curves", "figure_flow_rates", "figure_plateau_error",
    "figure_relative_error", "figure_soft_wall", "plot_pressure_family", "s_colours", "write_curves",
    "GALLERY", "Entry", "convergence_data", "coupled_error_data", "deformation_data", "figure_convergence",
    "figure_coupled_error", "figure_deformation", "build", "write_readme",
]
