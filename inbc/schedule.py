"""How much of Algorithm 1 each step redoes (``INBC(realloc=...)``): a strategy, one instance each.

``"full"`` (the paper): the prior refreshed at every change, a split test after every join, the
merge test over all pairs after every new cluster (one merge per test), every held point
reallocated after every step; a step costs O(N).

``"local"`` (default): cost per point independent of N. The prior is refreshed when the held set
has changed by ``prior_refresh`` (every change while fewer than 50 points are held), split tests
follow a geometric schedule, merge tests score only pairs with a changed (``dirty``) cluster and
cascade, only the members of the clusters a split or merge produced are reallocated, a round-robin
sweep moves a few held points per step, and consolidations (every point reallocated, every
cluster split-tested) follow a geometric schedule.
"""
from __future__ import annotations

from dataclasses import dataclass

REFRESH_EVERY_BELOW = 50  # held points below which "local" refreshes the prior at every change


@dataclass(frozen=True)
class Realloc:
    name: str
    refresh_every_change: bool
    split_after_every_join: bool
    reallocate_all_every_step: bool  # after a join or a new cluster
    merge_one_pair: bool  # one merge per merge test, over all pairs
    local_moves: bool  # sweeps, member reallocation after splits/merges, consolidations

    def refresh_threshold(self, prior_refresh: float, n_held: int) -> float:
        """Changes of the held set after which the prior is refreshed."""
        rate = 0.0 if self.refresh_every_change or n_held < REFRESH_EVERY_BELOW else prior_refresh
        return max(1.0, rate * n_held)


LOCAL = Realloc("local", refresh_every_change=False, split_after_every_join=False, reallocate_all_every_step=False,
                merge_one_pair=False, local_moves=True)
FULL = Realloc("full", refresh_every_change=True, split_after_every_join=True, reallocate_all_every_step=True,
               merge_one_pair=True, local_moves=False)
STRATEGIES = {s.name: s for s in (LOCAL, FULL)}
