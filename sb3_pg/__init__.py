"""sb3-pg: Vanilla Policy Gradient, Natural Policy Gradient and TRPO for Stable-Baselines3."""

from pathlib import Path

from sb3_pg.maskable import MaskableNPG, MaskableTRPO, MaskableVanillaPG
from sb3_pg.npg import NPG
from sb3_pg.trpo import TRPO
from sb3_pg.vpg import VPG, VanillaPG

__all__ = ["NPG", "TRPO", "VPG", "MaskableNPG", "MaskableTRPO", "MaskableVanillaPG", "VanillaPG"]
# The one place the version is written (pyproject.toml and the docs read the same file)
__version__ = (Path(__file__).parent / "version.txt").read_text().strip()
