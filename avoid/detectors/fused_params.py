"""Fitted parameters of the ``fused`` detector (`avoid.detectors.fused`).

Written by ``python docs/fit_fused.py --frames 300 --iterations 60``; do not edit
by hand. Fitted on 12 simulated datasets (aisle@0.5, aisle@1, aisle@2, people@1;
seeds 7001, 7002, 7003), 219583 peaks. Mean training objective (P_D at P_FA
<= 0.5 % and at <= 1 false obstacle per frame, averaged): 0.495 with the logistic
start, 0.751 after the direct search.
"""

PARAMS = {
    "features_version": 'fused-features-4',
    "features": ['prom', 'level', 'ca', 'go', 'so'],
    "window": {'train': 10, 'guard': 5},
    "weights": [0.58072679, 0.01301376, 1.0, 0.04367746, -0.67845463],
    "bias": 0.0,
    "fit_seeds": [7001, 7002, 7003],
}
