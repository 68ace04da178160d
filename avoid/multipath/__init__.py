"""Around-the-corner radar: floor plans, specular ray tracing, MPF/SLC detection and
localisation (Thai et al. 2019, *Detection-localization Algorithms in the Around-the-corner
Radar Problem*).

Modules
-------
images      image-method specular paths to point scatterers (used by the simulator)
plan        the floor plan (walls, radar pose, area and grid), ``plan.toml`` loader
raytrace    per-cell round-trip paths of a plan up to ``max_bounces`` per leg (PathTable)
received    the signal model: complex range profiles, delay -> column, zero-Doppler rejection
detect      MPF (eqs. 4-7), SLC (eq. 12), thresholds (eqs. 8, 13), P_D (eqs. 9, 14),
            path-count selection (eqs. 18-20)
localize    arg-max cell (eqs. 11, 15), ambiguity map, local maxima

Typical use::

    plan = load_plan("plan.toml")
    model = RangeModel.from_radar_config(config, window="hann")
    bases = plan_bases(plan, model, 1e-3)                  # M(x, y) by eqs. 18-19
    z = zero_doppler_reject(profiles)                      # complex [frames, N]
    t = mpf_statistic(bases, z).sum(axis=0)                # one block of K frames
    lam = cell_threshold(bases, 1e-3, "mpf", noise_var, n_frames=len(z) - 1)
    loc = localize(t, lam, bases)
"""

from avoid.multipath.detect import (
    CellBases,
    ResolvedPaths,
    bases_nbytes,
    build_bases,
    cell_threshold,
    chi2_threshold,
    design_path_count,
    detection_probability,
    estimate_amplitudes,
    marcum_q,
    mpf_adaptive,
    mpf_statistic,
    noise_threshold,
    paths_from_bins,
    plan_bases,
    resolve_paths,
    select_path_count,
    slc_statistic,
)
from avoid.multipath.localize import Localization, Peak, localize
from avoid.multipath.plan import (
    Plan,
    PlanError,
    estimate_bytes,
    load_plan,
    plan_from_dict,
    plan_to_dict,
    plan_to_toml,
    t_junction_plan,
)
from avoid.multipath.raytrace import (
    PathTable,
    leg_sequences,
    reachable_sequences,
    trace_grid,
    trace_points,
)
from avoid.multipath.received import (
    RangeModel,
    complex_noise,
    estimate_noise_var,
    range_profile,
    zero_doppler_noise_factor,
    zero_doppler_reject,
)

__all__ = [
    "CellBases",
    "Localization",
    "PathTable",
    "Peak",
    "Plan",
    "PlanError",
    "RangeModel",
    "ResolvedPaths",
    "bases_nbytes",
    "build_bases",
    "cell_threshold",
    "chi2_threshold",
    "design_path_count",
    "complex_noise",
    "detection_probability",
    "estimate_amplitudes",
    "estimate_bytes",
    "estimate_noise_var",
    "leg_sequences",
    "reachable_sequences",
    "load_plan",
    "localize",
    "marcum_q",
    "mpf_adaptive",
    "mpf_statistic",
    "noise_threshold",
    "paths_from_bins",
    "plan_bases",
    "plan_from_dict",
    "plan_to_dict",
    "plan_to_toml",
    "range_profile",
    "resolve_paths",
    "select_path_count",
    "slc_statistic",
    "t_junction_plan",
    "trace_grid",
    "trace_points",
    "zero_doppler_noise_factor",
    "zero_doppler_reject",
]
