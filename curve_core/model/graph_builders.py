"""Graph builders of the baselines: all pairs (dense GCN) and roadscene2vec-style rules.

Both return typed edges as a boolean ``(F, N, N, R)`` tensor (``[f, i, j, r]``: an edge of type
``r`` from source ``i`` to target ``j``). The learned builders (CURVE, RS2G) live in
:mod:`curve_core.model.curve`, because their edges come from trained modules.
"""

from __future__ import annotations

import torch
from torch import Tensor

from curve_core.features import CATEGORY_INDEX
from curve_core.model.structure import pair_mask

# Relations of the rule-based graph (roadscene2vec's distance, direction and lane relations,
# measured in normalised image space because the service sees only 2-D boxes).
RULE_RELATIONS: tuple[str, ...] = (
    "near_coll",
    "super_near",
    "very_near",
    "near",
    "visible",
    "front_left",
    "front_right",
    "rear_left",
    "rear_right",
    "isIn",
)
# Upper bounds of the distance buckets, as a fraction of the image diagonal (bottom centres).
RULE_DISTANCE_BOUNDS: tuple[float, ...] = (0.05, 0.1, 0.2, 0.35, 0.6)
NUM_RULE_RELATIONS = len(RULE_RELATIONS)


def dense_relations(node_mask: Tensor) -> Tensor:
    """Every ordered pair of real nodes, one relation type: ``(F, N) -> (F, N, N, 1)``."""
    return pair_mask(node_mask).unsqueeze(-1)


def rule_relations(x: Tensor, node_mask: Tensor) -> Tensor:
    """Distance, direction and lane-membership relations from the boxes alone.

    For each ordered pair of non-lane objects ``(i, j)`` closer than the ``visible`` bound, one
    distance-bucket edge and one direction edge (where ``j`` lies from ``i``: up the image is
    "front"); each non-lane object also gets an ``isIn`` edge to the lane anchor nearest its
    bottom centre.

    Shapes: ``x (F, N, 15)``, ``node_mask (F, N)`` -> ``(F, N, N, len(RULE_RELATIONS))``.
    """
    lane = x[..., 6 + CATEGORY_INDEX["lane"]] > 0.5  # (F, N)
    obj = node_mask & ~lane
    foot = torch.stack([(x[..., 0] + x[..., 2]) / 2, x[..., 3]], dim=-1)  # (F, N, 2)
    delta = foot.unsqueeze(1) - foot.unsqueeze(2)  # (F, N, N, 2): j minus i
    dist = delta.norm(dim=-1) / 2**0.5  # (F, N, N), fraction of the diagonal
    candidates = pair_mask(obj)
    bounds = torch.tensor(RULE_DISTANCE_BOUNDS, dtype=x.dtype, device=x.device)
    bucket = torch.bucketize(dist, bounds, right=True)  # (F, N, N), 5 = beyond visible
    close = candidates & (bucket < len(RULE_DISTANCE_BOUNDS))
    direction = 5 + 2 * (delta[..., 1] > 0).long() + (delta[..., 0] > 0).long()  # (F, N, N)
    r = NUM_RULE_RELATIONS
    rel = torch.zeros(*candidates.shape, r, dtype=torch.bool, device=x.device)  # (F, N, N, R)
    rel |= close.unsqueeze(-1) & (torch.arange(r, device=x.device) == bucket.unsqueeze(-1))
    rel |= close.unsqueeze(-1) & (torch.arange(r, device=x.device) == direction.unsqueeze(-1))
    lane_x = ((x[..., 0] + x[..., 2]) / 2).masked_fill(~(lane & node_mask), float("inf"))
    gap = (foot[..., 0].unsqueeze(-1) - lane_x.unsqueeze(-2)).abs()  # (F, N, N): object to lane
    nearest = gap.argmin(dim=-1)  # (F, N)
    has_lane = (lane & node_mask).any(dim=-1, keepdim=True)  # (F, 1)
    member = torch.zeros_like(candidates).scatter_(-1, nearest.unsqueeze(-1), True)
    rel[..., r - 1] = member & (obj & has_lane).unsqueeze(-1)
    return rel
