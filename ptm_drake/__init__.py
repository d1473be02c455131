"""ptm-drake: IRPA (Cui et al. 2024) and RRT baselines, with a Drake robot system.

The algorithms live here and import no pydrake; ``systems/`` holds the Drake
LeafSystems and imports this package.
"""

__version__ = "0.1.0"
