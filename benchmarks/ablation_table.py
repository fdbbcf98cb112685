"""The README's ablation table, one line per `gendrive compare` JSON in `benchmarks/results/`.

Each line names what changed between run A and run B and reads the paired score difference, its 95 % bootstrap
interval and the sign-flip p-value from the comparison file, plus the sub-scores that moved most, so the table is
regenerated from measured files only:

    python benchmarks/ablation_table.py            # prints the markdown table
    python benchmarks/ablation_table.py --out benchmarks/results/ablations.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"

#: (comparison file, what B changes against A); A and B are named in the file
ABLATIONS = (
    ("published_v1_v2.json", "v1 -> v2: 4000 more steps with `--perturb 0.5`"),
    ("perturbation_ablation_60.json", "ego-state perturbation alone, `--perturb 0.5` at equal steps (5000)"),
    ("training_length_v2_step10000.json", "training length: v2's run at step 10,000 (v2: 8000)"),
    ("training_length_v2_step11000.json", "training length: v2's run at step 11,000"),
    ("training_length_v2_step13000.json", "training length: v2's run at step 13,000"),
    ("published_v2_single_multi.json", "16 samples + PDM selection instead of one sample"),
    ("learned_v2.json", "16 samples + the learned evaluator (`evaluator_v2.json`) instead of one sample"),
    ("learned_vs_pdm_v2.json", "16 samples: the learned evaluator's choice instead of PDM's"),
    ("sampling_noise_scenario_v2.json", "sampling: the same noise at every replanning step (`-p noise=scenario`)"),
    ("sampling_temperature_0.5_v2.json", "sampling: temperature 0.5 (`-p temperature=0.5`)"),
    ("sampling_temperature_0_v2.json", "sampling: temperature 0, each step's mean (`-p temperature=0`)"),
    ("ddpo_pdm_v2_step150.json", "DDPO, PDM reward, 150 steps at lr 1e-4 (single)"),
    ("ddpo_pdm_v2_step200.json", "DDPO, PDM reward, 200 steps at lr 1e-4 (single)"),
    ("ddpo_pdm_v2_step250.json", "DDPO, PDM reward, 250 steps at lr 1e-4 (single)"),
    ("ddpo_pdm_v2.json", "DDPO, PDM reward, 300 steps at lr 1e-4 (single)"),
    ("ddpo_pdm_alpha0_v2.json", "DDPO, PDM reward, 300 steps, no regulariser (alpha 0)"),
    ("ddpo_learned_v2.json", "DDPO, the learned reward, 200 steps at lr 1e-4 (single)"),
    ("ddpo_zero_v2.json", "DDPO control, zero reward (the regulariser alone), 300 steps (single)"),
    ("ddpo_zero_v2_step500.json", "DDPO control, zero reward, continued to step 500 (single)"),
    ("ddpo_zero_v2_step800.json", "DDPO control, zero reward, continued to step 800 (single)"),
    ("ddpo_pdm_vs_zero_v2.json", "DDPO, 300 steps: the PDM reward instead of the zero-reward control"),
    ("ddpo_pdm_alpha1_v2.json", "DDPO, PDM reward, 300 steps, alpha 1 (single)"),
    ("ddpo_pdm_alpha1_vs_zero_v2.json", "DDPO, 300 steps: PDM reward at alpha 1 instead of the zero-reward control"),
    ("ddpo_pdm_alpha0.1_v2.json", "DDPO, PDM reward, 300 steps, alpha 0.1 (single)"),
    ("ddpo_pdm_alpha0.1_vs_zero_v2.json", "DDPO, 300 steps: PDM reward at alpha 0.1 instead of the zero-reward one"),
    (
        "ddpo_pdm_alpha1_ctx_vs_zero_v2.json",
        "DDPO, 300 steps: PDM reward, alpha 1, per-context normalisation, vs the control",
    ),
    ("real_ddpo_pdm_v2.json", "real-data suite: `sumo-small-v2-ddpo-pdm` instead of v2 (single)"),
    ("real_ddpo_pdm_vs_zero_v2.json", "real-data suite: the PDM-reward fine-tune instead of the zero-reward control"),
    ("knn64_inference_v2.json", "v2's weights with k = 64 neighbours at inference (trained with 32)"),
    ("ft_learned_vs_ft_single_v2.json", "`sumo-small-v2-ddpo-pdm`: 16 samples + learned evaluator vs single"),
    ("ft_learned_vs_learned_v2.json", "Multiple + Learned: the fine-tuned generator instead of v2"),
    ("checkpoint_average_10k_13k_v2.json", "the mean of the weights of v2's run at steps 10k-13k (after the fact)"),
    ("checkpoint_average_vs_step13000.json", "the same mean of 10k-13k instead of step 13,000 alone"),
    ("ema_vs_online_step15000.json", "weight average (`--ema 0.999`, from 13k) instead of the weights, step 15k"),
    ("ema_vs_online_step20000.json", "weight average instead of the optimizer's weights, same run, step 20k"),
    ("ema_15000_v2.json", "v2's run resumed with `--ema 0.999`: the average at step 15,000 instead of v2"),
    ("ema_20000_v2.json", "v2's run resumed with `--ema 0.999`: the average at step 20,000 instead of v2"),
    ("real_ema_20000_v2.json", "real-data suite: the average at step 20,000 instead of v2 (single)"),
    ("demo_model_perturb_sumo300.json", "the demo's model (2000 steps): `--perturb 0.5` instead of the paper's"),
    ("demo_model_ema_sumo300.json", "the demo's model: `--ema 0.999` (its default now) instead of the paper's"),
    ("demo_model_perturb_ema_sumo300.json", "the demo's model: `--perturb 0.5 --ema 0.999` instead of the paper's"),
    ("demo_model_perturb_on_ema_sumo300.json", "the demo's model: `--perturb 0.5` added to `--ema 0.999`"),
    ("demo_model_knn64_sumo300.json", "the demo's model (`--ema 0.999`) trained with k = 64 neighbours instead of 32"),
    ("demo_model_4k_sumo300.json", "the demo's model: 4000 steps instead of 2000 (same schedule, same data)"),
    ("demo_model_medium_sumo300.json", "the demo's model: `--config medium` (2.4 M parameters) instead of small"),
    ("demo_model_medium_vs_4k_sumo300.json", "medium at 2000 steps instead of small at 4000 (more wall time)"),
    ("ddpo_pdm_alpha1_v2_step800.json", "DDPO, PDM reward, alpha 1, continued to step 800 (single)"),
    ("ddpo_pdm_alpha1_v2_step1000.json", "DDPO, PDM reward, alpha 1, continued to step 1000 (single)"),
    ("ddpo_pdm_alpha1_v2_step1000_vs_300.json", "DDPO, PDM reward, alpha 1: step 1000 instead of step 300"),
    ("horizon_8s_v2.json", "v2 simulated 8 s (`--horizon 8`) instead of to the scenario's end (15 s)"),
    ("demo_recipe_cache10k_sumo300.json", "the demo's recipe, 4000 steps: the 10k-scenario cache instead of the 600"),
    ("ddpo_pdm_alpha1_ema20k.json", "DDPO, PDM reward, alpha 1, 300 steps from the average at 20k (vs that base)"),
    ("ddpo_pdm_alpha1_ema20k_vs_v2.json", "the same fine-tune of the average at 20k instead of v2"),
    ("ddpo_pdm_alpha1_ema20k_vs_v2_ft.json", "DDPO alpha 1, 300 steps: from the average at 20k instead of from v2"),
    ("ddpo_zero_alpha1_ema20k.json", "DDPO control, zero reward, alpha 1, 300 steps from the average at 20k (vs base)"),
    (
        "ddpo_pdm_alpha1_ema20k_vs_zero.json",
        "from the average at 20k: the PDM reward instead of the zero-reward control",
    ),
    ("ddpo_learned_alpha1_ema20k.json", "DDPO, learned reward (`reward-v2`), alpha 1, 300 steps from the 20k average"),
    ("ddpo_learned_alpha1_ema20k_vs_zero.json", "from the average at 20k: learned reward instead of zero reward"),
    ("ddpo_learned_vs_pdm_alpha1_ema20k.json", "from the average at 20k: learned reward instead of PDM reward"),
    ("ema20k_multi_pdm_vs_single.json", "the average at 20k: 16 samples + PDM selection instead of one sample"),
    ("ema20k_multi_learned_vs_single.json", "the average at 20k: 16 samples + `reward-ema20k` instead of one sample"),
    ("ema20k_multi_learned_vs_pdm.json", "the average at 20k, 16 samples: `reward-ema20k`'s choice instead of PDM's"),
    ("ddpo_learned2_alpha1_ema20k.json", "DDPO, reward `reward-ema20k`, alpha 1, 300 steps from the 20k average"),
    ("ddpo_learned2_alpha1_ema20k_vs_zero.json", "from the average at 20k: `reward-ema20k` instead of zero reward"),
    ("ddpo_learned2_vs_pdm_alpha1_ema20k.json", "from the average at 20k: `reward-ema20k` instead of PDM reward"),
    ("ft_learned2_multi_vs_single.json", "the `reward-ema20k` fine-tune: 16 samples + `reward-ema20k` vs one sample"),
    ("ft_learned2_multi_vs_base_multi.json", "Multiple + Learned: the `reward-ema20k` fine-tune instead of its base"),
    (
        "ft_learned2_single_vs_base_multi_learned.json",
        "the `reward-ema20k` fine-tune, single, against the base's Multiple + Learned",
    ),
    ("v3_multi_learned_vs_single.json", "`sumo-small-v3`: 16 samples + `reward-ema20k` instead of one sample"),
    ("v3_multi_learned_vs_base_multi_learned.json", "Multiple + Learned (`reward-ema20k`): v3 instead of its base"),
    (
        "real_avg20k_multi_learned_v1_vs_single.json",
        "real-data suite: the 20k average + 16 samples + evaluator-v1 vs single",
    ),
    ("real_v3_multi_learned_v1_vs_single.json", "real-data suite: v3 + 16 samples + evaluator-v1 instead of v3 single"),
    ("v3_multi_pdm_vs_single.json", "`sumo-small-v3`: 16 samples + PDM selection instead of one sample"),
    ("ema20k_multi_learned_5k_vs_single.json", "the average at 20k: 16 samples + `reward-ema20k-5k` vs single"),
    ("ema20k_multi_learned_5k_vs_v1.json", "Multiple + Learned: `reward-ema20k-5k` instead of `reward-ema20k`"),
    ("ddpo_rules_alpha1_ema20k.json", "DDPO, reward `rules` (the judge), alpha 1, 300 steps from the 20k average"),
    ("ddpo_rules_alpha1_ema20k_vs_zero.json", "from the average at 20k: the `rules` reward instead of zero reward"),
    ("ddpo_rules_vs_pdm_alpha1_ema20k.json", "from the average at 20k: the `rules` reward instead of the PDM reward"),
    ("ema20k_multi_learned_futrel_vs_v1.json", "Multiple + Learned: evaluator v2 (time-aligned) instead of v1"),
    ("ema20k_multi_learned_futrel3600_vs_1600.json", "Multiple + Learned: evaluator v2's run, step 3600 not 1600"),
    ("ddpo_learned_v2_alpha1_ema20k_vs_zero.json", "from the average at 20k: reward evaluator v2 instead of zero"),
    ("ddpo_learned_v2_alpha0.3_ema20k_vs_zero.json", "from the average at 20k: reward v2 at alpha 0.3 instead of zero"),
    ("ddpo_learned_v2_alpha0.3_vs_alpha1_ema20k.json", "DDPO, reward v2: alpha 0.3 instead of 1"),
    ("ddpo_learned_v2_alpha0.1_ema20k_vs_zero.json", "from the average at 20k: reward v2 at alpha 0.1 instead of zero"),
    ("ddpo_learned_v2_alpha0.1_vs_alpha0.3_ema20k.json", "DDPO, reward v2: alpha 0.1 instead of 0.3"),
    ("ddpo_learned_v2_alpha0.3_step400_vs_300.json", "DDPO, reward v2, alpha 0.3: step 400 instead of 300"),
    ("ddpo_learned_v2_alpha0.3_step600_vs_300.json", "DDPO, reward v2, alpha 0.3: step 600 instead of 300"),
    ("ddpo_learned_v2_alpha0.3_step600_vs_zero600.json", "DDPO to step 600: reward v2 (alpha 0.3) instead of zero"),
    ("ddpo_zero_alpha1_ema20k_step600_vs_300.json", "DDPO control, zero reward from the average: step 600, not 300"),
    ("ddpo_pdm_alpha0.3_ema20k_vs_zero.json", "from the average at 20k: PDM reward at alpha 0.3 instead of zero"),
    ("ddpo_pdm_vs_learned_v2_alpha0.3_ema20k.json", "DDPO at alpha 0.3: the PDM reward instead of evaluator v2"),
    ("ft_v4_multi_vs_single.json", "`sumo-small-v4`: 16 samples + evaluator v2 instead of one sample"),
    ("ft_v4_multi_vs_base_multi_learned_v2.json", "Multiple + evaluator v2: `sumo-small-v4` instead of its base"),
    ("ft_v4_single_vs_base_multi_learned_v2.json", "`sumo-small-v4` single, not base + 16 samples + evaluator v2"),
    ("ft_v4_multi_vs_base_single.json", "`sumo-small-v4` + 16 samples + evaluator v2 instead of its base single"),
    ("ft_v2reward_multi_vs_single.json", "fine-tuned (reward v2, alpha 1): 16 samples + evaluator v2 instead of one"),
    ("ft_v2reward_multi_vs_base_multi_learned_v2.json", "Multiple + evaluator v2: reward-v2 fine-tune, not its base"),
    ("demo_ft100_sumo300.json", "the demo's fine-tune (100 DDPO steps from v2, its own evaluator) instead of v2"),
    ("demo_zero100_sumo300.json", "the same 100 steps with zero reward (the regulariser alone) instead of v2"),
    ("demo_ft100_vs_zero_sumo300.json", "the demo's 100 DDPO steps: its evaluator's reward instead of zero"),
    ("warm_start_8000_vs_avg20k.json", "the average at 20k trained 8000 more steps (`--init`) instead of it"),
    ("warm_start_12000_vs_avg20k.json", "the average at 20k trained 12,000 more steps (`sumo-small-v5`) instead of it"),
    ("ddpo_learned_v2_alpha0.3_v5.json", "DDPO, reward v2, alpha 0.3, 300 steps from `sumo-small-v5`: `sumo-small-v6`"),
    ("ddpo_v5_vs_v4.json", "`sumo-small-v6` instead of `sumo-small-v4` (the same fine-tune of a better base)"),
    (
        "ft_v5_single_vs_base_multi_learned_v2.json",
        "`sumo-small-v6` single, not the 20k average + 16 samples + eval. v2",
    ),
    ("v5_multi_learned_vs_single.json", "`sumo-small-v5`: 16 samples + evaluator v2 instead of one sample"),
    ("v5_multi_learned_vs_avg20k_multi_learned.json", "Multiple + evaluator v2: `sumo-small-v5`, not the 20k average"),
    ("ft_v6_single_vs_v5_multi_learned.json", "`sumo-small-v6` single, not its base + 16 samples + evaluator v2"),
    ("ft_v6_multi_vs_single.json", "`sumo-small-v6`: 16 samples + evaluator v2 instead of one sample"),
    ("ft_v6_multi_vs_v5_multi_learned.json", "Multiple + evaluator v2: `sumo-small-v6` instead of its base"),
    ("ddpo_zero_alpha0.3_v5.json", "DDPO control, zero reward, 300 steps from `sumo-small-v5` (vs v5)"),
    ("ddpo_learned_v2_alpha0.3_v5_vs_zero.json", "from `sumo-small-v5`: reward v2 (`sumo-small-v6`) instead of zero"),
    ("v5_multi_pdm_vs_single.json", "`sumo-small-v5`: 16 samples + PDM selection instead of one sample"),
    ("v5_multi_learned_vs_pdm.json", "`sumo-small-v5`, 16 samples: evaluator v2's choice instead of PDM's"),
    ("deep_8000_vs_v5.json", "`sumo-small-v5` grown to 4 + 4 layers, 8000 steps (`--init`, `--set`) instead of it"),
    ("deep_16000_vs_v5.json", "`sumo-small-v5` grown to 4 + 4 layers, 16,000 steps instead of it"),
    ("real_deep_16000_vs_v5.json", "real-data suite: `sumo-small-v5` grown to 4 + 4 layers, 16,000 steps, not v5"),
    ("ddpo_learned_v2_alpha0.3_deep.json", "DDPO, v6's recipe, from v5 grown to 4 + 4 layers (vs that base)"),
    ("ddpo_deep_vs_v6.json", "the same fine-tune of the 4 + 4 base instead of `sumo-small-v6`"),
    ("real_ddpo_learned_v2_alpha0.3_deep.json", "real-data suite: that fine-tune of the 4 + 4 base, not the base"),
    ("deep_multi_learned_vs_single.json", "the 4 + 4 base: 16 samples + evaluator v2 instead of one sample"),
    ("deep_multi_learned_vs_v5_multi_learned.json", "Multiple + evaluator v2: the 4 + 4 base instead of v5"),
    ("ft_deep_single_vs_deep_multi_learned.json", "its fine-tune, single, not the 4 + 4 base + 16 samples + eval. v2"),
)


def line(path: Path, change: str) -> dict:
    """One ablation's figures from its comparison file."""
    data = json.loads(path.read_text())
    score = data["overall"]["score"]
    return {
        "change": change,
        "file": path.name,
        "run_a": data["run_a"],
        "run_b": data["run_b"],
        "scenarios": score["count"],
        "score_a": score["mean_a"],
        "score_b": score["mean_b"],
        "difference": score["difference"],
        "interval": score["interval"],
        "p_value": score["p_value"],
        "collision": data["overall"]["collision"]["difference"],
        "progress": data["overall"]["progress"]["difference"],
    }


def markdown(rows: list[dict]) -> str:
    head = (
        "| change (B against A) | scenarios | score A -> B | B - A [95 % CI], p | no collision, progress B - A "
        "| file |\n"
        "|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {r['change']} | {r['scenarios']} | {r['score_a']:.3f} -> {r['score_b']:.3f} | "
        f"{r['difference']:+.3f} [{r['interval'][0]:+.3f}, {r['interval'][1]:+.3f}], {r['p_value']:.3f} | "
        f"{r['collision']:+.3f}, {r['progress']:+.3f} | `{r['file']}` |\n"
        for r in rows
    )
    return head + body


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, help="also write the rows as JSON here")
    args = parser.parse_args()
    rows = [line(RESULTS / name, change) for name, change in ABLATIONS if (RESULTS / name).is_file()]
    missing = [name for name, _ in ABLATIONS if not (RESULTS / name).is_file()]
    print(markdown(rows), end="")
    if missing:
        print(f"\nnot measured yet (no file): {', '.join(missing)}")
    if args.out:
        args.out.write_text(json.dumps({"rows": rows, "missing": missing}, indent=2) + "\n")


if __name__ == "__main__":
    main()
