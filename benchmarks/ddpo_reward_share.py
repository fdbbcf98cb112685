"""How much of a DDPO run's weight change is the reward's: each run's denoiser against the zero-reward control.

    python benchmarks/ddpo_reward_share.py --base pretrained:sumo-small-v2 --control runs/ddpo-zero-v2 \
        --runs runs/ddpo-pdm-v2,runs/ddpo-learned-v2,runs/ddpo-pdm-alpha1-v2 --steps 200,250,300

The control (`gendrive train ddpo --reward zero`) has advantages 0, so only Eq. (5)'s regulariser moves it. With
the same contexts, noise and settings, a run whose reward adds nothing ends where the control does. For every run
and step (where both have that checkpoint): the L2 norm over the denoiser's parameters of run - base, control -
base and run - control, and their ratio (run - control) / (run - base), the reward's share of the movement (it is
only comparable between runs of the same α: the control is the α = 10 one unless `--control` names another).
Also checks that the encoder is bit-identical to the base's in every checkpoint read. Writes
benchmarks/results/ddpo_reward_share.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from safetensors.torch import load_file

from gendrive.models.generator import WEIGHTS_FILE
from gendrive.train.checkpoint import checkpoint_dir, resolve_checkpoint

OUT = Path(__file__).parent / "results" / "ddpo_reward_share.json"


def denoiser_distance(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    """L2 norm of a - b over the denoiser's parameters."""
    keys = [k for k in a if k.startswith("denoiser.")]
    return float(torch.sqrt(sum(((a[k].double() - b[k].double()) ** 2).sum() for k in keys)))


def encoder_identical(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a if not k.startswith("denoiser."))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--base", default="pretrained:sumo-small-v2")
    parser.add_argument("--control", required=True)
    parser.add_argument("--runs", required=True)
    parser.add_argument("--steps", default="200,250,300")
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args()

    base = load_file(resolve_checkpoint(args.base) / WEIGHTS_FILE)
    rows = []
    for run in args.runs.split(","):
        for step in (int(s) for s in args.steps.split(",")):
            files = [checkpoint_dir(Path(r), step) / WEIGHTS_FILE for r in (run, args.control)]
            if not all(f.is_file() for f in files):
                continue
            weights, control = (load_file(f) for f in files)
            moved, reward_part = denoiser_distance(weights, base), denoiser_distance(weights, control)
            rows.append(
                {
                    "run": run,
                    "step": step,
                    "run_minus_base": moved,
                    "control_minus_base": denoiser_distance(control, base),
                    "run_minus_control": reward_part,
                    "reward_share": reward_part / moved if moved else None,
                    "encoder_identical_to_base": encoder_identical(weights, base) and encoder_identical(control, base),
                }
            )
            print(json.dumps(rows[-1]))
    result = {
        "command": "python benchmarks/ddpo_reward_share.py "
        + " ".join(f"--{k} {v}" for k, v in vars(args).items() if k != "out"),
        "base": args.base,
        "control": args.control,
        "rows": rows,
    }
    Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
