"""Fitted parameters of the ``fused`` detector (`avoid.detectors.fused`).

Written by ``python docs/fit_fused.py --frames 300``; do not edit by hand. Fitted on
12 simulated datasets (aisle@0.5, aisle@1, aisle@2, people@1; seeds
7001, 7002, 7003), 144888 positive and 74695 negative peaks;
weighted logistic loss 0.5361.
"""

PARAMS = {
    "features_version": 'fused-features-2',
    "features": ['safa', 'prom', 'level'],
    "window": {'train': 10, 'guard': 5, 'D': 15},
    "weights": [-0.42638447, 0.00643864, 0.1259433],
    "bias": 3.54111522,
    "fit_seeds": [7001, 7002, 7003],
}
