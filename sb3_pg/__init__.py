"""sb3-pg: Vanilla Policy Gradient, NPG, TRPO and ACKTR for Stable-Baselines3, with masked and recurrent variants."""

from pathlib import Path

from sb3_pg.acktr import ACKTR
from sb3_pg.maskable import MaskableACKTR, MaskableNPG, MaskableTRPO, MaskableVanillaPG
from sb3_pg.npg import NPG
from sb3_pg.recurrent import RecurrentNPG, RecurrentTRPO, RecurrentVanillaPG
from sb3_pg.trpo import TRPO
from sb3_pg.vpg import VPG, VanillaPG

__all__ = ["ACKTR", "NPG", "TRPO", "VPG", "MaskableACKTR", "MaskableNPG", "MaskableTRPO", "MaskableVanillaPG",
           "RecurrentNPG", "RecurrentTRPO", "RecurrentVanillaPG", "VanillaPG"]
# The one place the version is written (pyproject.toml and the docs read the same file)
__version__ = (Path(__file__).parent / "version.txt").read_text().strip()
