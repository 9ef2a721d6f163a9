import torch

from curve_core.features import Detection, Frame, default_anchors, frame_features
from curve_core.model.graph_builders import RULE_RELATIONS, rule_relations


def test_rule_relations_hand_case() -> None:
    # ego anchor bottom centre (0.5, 1.0); car A straight ahead and close, car B far up-left.
    frame = Frame(100, 100, [Detection("car", (45, 80, 55, 96)), Detection("car", (5, 5, 15, 10))])
    x = torch.from_numpy(frame_features(frame, default_anchors())).unsqueeze(0)
    rel = rule_relations(x, torch.ones(1, 6, dtype=torch.bool))[0]
    names = {(i, j, RULE_RELATIONS[r]) for i, j, r in rel.nonzero().tolist()}
    ego, a, b = 0, 4, 5
    assert (ego, a, "near_coll") in names  # 0.04 / sqrt(2) of the diagonal apart
    assert (ego, a, "front_left") in names or (ego, a, "front_right") in names
    assert (a, ego, "rear_left") in names or (a, ego, "rear_right") in names
    assert not any(i == ego and j == b for i, j, _ in names)  # beyond "visible"
    assert (a, 2, "isIn") in names and (b, 1, "isIn") in names  # middle lane, left lane
    assert not any(i in (1, 2, 3) for i, _, _ in names)  # lanes send nothing
    assert all(i != j for i, j, _ in names)
