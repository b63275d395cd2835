"""Adversaries that serve as yardsticks: the exact worst case over short horizons, the search
attacker for long episodes, and the falsifier of the theorems (docs/architecture.md, layer "adversary":
it imports the engines and the analysis, and the envs import it)."""

from .exhaustive import OBJECTIVES, SearchResult, exhaustive
from .rollout import Period, Rows, fresh_rows, periods_of

__all__ = ["OBJECTIVES", "Period", "Rows", "SearchResult",
           "exhaustive", "fresh_rows", "periods_of"]
