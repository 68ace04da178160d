"""radar-avoid core: pure numpy/scipy computation, no I/O.

Subpackages and modules
-----------------------
frames      the typed messages exchanged by every node
detectors   range-profile detectors (CFAR family and Safa et al. 2021), one signature
beamform    Bartlett and Capon beamformers over per-antenna range bins
obstacles   detected bins -> clustered, interpolated obstacles
multipath   floor plans, ray tracing, MPF/SLC detection and around-the-corner localisation
sectors     obstacles of every radar + attitude -> the 72-sector map
roc         the ROC metric of Safa et al. 2021 on arrays (matching, threshold sweep, P_D, P_FA)
nodes       the pure node logic the service wires
"""

__version__ = "0.1.0"
