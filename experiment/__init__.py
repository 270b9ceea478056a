"""pHRI perceived-safety platform: controller, devices, real-time loop, protocols and sessions.

Units everywhere are SI: positions in m, velocities in m/s, forces in N, times in s.
"""

__version__ = "0.1.0"
