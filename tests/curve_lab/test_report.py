"""The Markdown tables of the evaluation report."""

from curve_lab.report import ablation_table
from curve_lab.results import VariantSummary


def stat(mean: float, std: float = 0.0, n: int = 3) -> dict[str, float]:
    return {"mean": mean, "std": std, "n": n}


def test_ablation_table_shows_acc_auc_mcc_per_domain_and_skips_missing_variants() -> None:
    block = {"acc": stat(0.8, 0.01), "auc": stat(0.9, 0.02), "mcc": stat(0.4, 0.03)}
    shifted = {"acc": stat(0.5), "auc": stat(0.6), "mcc": stat(0.1)}
    summary = {
        "curve": VariantSummary(
            seeds=[0, 1, 2],
            test={**block, "avg_degree": stat(6.0)},
            shifted=shifted,
            separation={},
            dota_auc=stat(float("nan")),
            tau=[0.9] * 3,
            train_seconds=[1.0] * 3,
        )
    }
    lines = ablation_table(summary, ["curve", "no_intervention"]).splitlines()
    assert lines[0] == "| Variant | ID Acc / AUC / MCC | OOD Acc / AUC / MCC | Avg Deg |"
    assert lines[2] == (
        "| curve | 80.00 ± 1.00 / 90.00 ± 2.00 / 40.00 ± 3.00 "
        "| 50.00 ± 0.00 / 60.00 ± 0.00 / 10.00 ± 0.00 | 6.00 ± 0.00 |"
    )
    assert len(lines) == 3
