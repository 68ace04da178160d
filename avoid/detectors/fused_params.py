"""Fitted parameters of the ``fused`` detector (`avoid.detectors.fused`).

Written by ``python tools/fit_fused.py --layouts 40 --iterations 60``; do not
edit by hand. Fitted on the validated simulator only: dense-aisle, 40 layouts of
5 frames (seeds 7001-7040), 12786 peaks. Mean training objective (P_D at P_FA
<= 0.5 % and at <= 1 false obstacle per frame, averaged): 0.599 with the logistic
start, 0.843 after the direct search.
"""

PARAMS = {
    "features_version": "fused-features-4",
    "features": ["prom", "level", "ca", "go", "so"],
    "window": {"train": 10, "guard": 5},
    "weights": [1.0, 0.51292994, 0.64189169, -0.3938507, -0.06095902],
    "bias": 0.0,
    "fit_seeds": [
        7001,
        7002,
        7003,
        7004,
        7005,
        7006,
        7007,
        7008,
        7009,
        7010,
        7011,
        7012,
        7013,
        7014,
        7015,
        7016,
        7017,
        7018,
        7019,
        7020,
        7021,
        7022,
        7023,
        7024,
        7025,
        7026,
        7027,
        7028,
        7029,
        7030,
        7031,
        7032,
        7033,
        7034,
        7035,
        7036,
        7037,
        7038,
        7039,
        7040,
    ],
}
