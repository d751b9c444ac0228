"""sb3-pg: Vanilla Policy Gradient, Natural Policy Gradient and TRPO for Stable-Baselines3."""

from sb3_pg.npg import NPG
from sb3_pg.trpo import TRPO
from sb3_pg.vpg import VPG, VanillaPG

__all__ = ["NPG", "TRPO", "VPG", "VanillaPG"]
__version__ = "0.1.0"
