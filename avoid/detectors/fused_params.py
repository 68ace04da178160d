"""Fitted parameters of the ``fused`` detector (`avoid.detectors.fused`).

Written by ``python docs/fit_fused.py --frames 200``; do not edit by hand. Fitted on
6 simulated datasets (aisle@1, people@1; seeds
7001, 7002, 7003), 17027 positive and 193897 negative bins;
weighted logistic loss 0.1762.
"""

PARAMS = {
    "features_version": 'fused-features-1',
    "features": ['safa', 'prom', 'level', 'peak'],
    "window": {'train': 10, 'guard': 5, 'D': 15},
    "weights": [0.318795, 0.122808, 2.069516, 1.576878],
    "bias": -3.64124,
    "mean": [0.197184, 2.089979, -32.492607, 0.293542],
    "scale": [0.319583, 6.169658, 9.734229, 0.455384],
    "fit_seeds": [7001, 7002, 7003],
}
