"""How strongly goal guidance (§III-D, `gendrive.prefs.guidance`) steers the ego towards its anchors, by scale.

    OMP_NUM_THREADS=1 python benchmarks/guidance_sweep.py --cache runs/cache10k --anchors runs/prefs-v2/anchors.json
        [--checkpoint pretrained:sumo-small-v2] [--scenes 24] [--scales 0,1,10,100,1000] [--iterations 5]

Takes `--scenes` samples of the cache's val split (a seeded permutation, as `gendrive prefs generate` draws them)
and generates, for every scale, one batch of S = len(anchors) joint futures per scene with sample j guided
towards anchor j, the same noise for every scale (so scale 0 is the unguided reference). Reports per scale the
means over scenes of `gendrive.prefs.generate.scene_stats` (endpoint error to the own anchor, share of samples
whose nearest anchor is their own, spread of the end points and plans) and the CPU seconds per scene. Whether
the guided scenes stay on the road is not measured here (the filters of `gendrive prefs pairs` do that). Writes
benchmarks/results/guidance_sweep.json with the machine facts.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from gendrive.features.dataset import CachedSamples
from gendrive.models.generator import GenDrive
from gendrive.prefs.anchors import Anchors
from gendrive.prefs.generate import choose_samples, scene_stats
from gendrive.prefs.guidance import guided_generate
from gendrive.train.checkpoint import resolve_checkpoint
from machine_facts import machine

OUT = Path(__file__).parent / "results" / "guidance_sweep.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cache", required=True)
    parser.add_argument("--anchors", required=True)
    parser.add_argument("--checkpoint", default="pretrained:sumo-small-v2")
    parser.add_argument("--scenes", type=int, default=24)
    parser.add_argument("--scales", default="0,1,10,100,1000")
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args()

    torch.set_num_threads(1)
    model = GenDrive.from_pretrained(resolve_checkpoint(args.checkpoint)).eval()
    anchors = Anchors.load(args.anchors)
    goals = torch.tensor(anchors.goals, dtype=torch.float32)
    data = CachedSamples(args.cache, "val")
    indices = choose_samples(data, args.scenes, args.seed)
    rows = []
    for scale in [float(s) for s in args.scales.split(",")]:
        stats, start = [], time.process_time()
        for index in indices:
            batch = {k: torch.from_numpy(v) for k, v in data.read([int(index)]).items()}
            generator = torch.Generator().manual_seed(args.seed * 1_000_003 + int(index))
            scenes = guided_generate(model, batch, goals, generator, scale, args.iterations)
            stats.append(scene_stats(scenes.states[0].numpy(), anchors.goals.astype(np.float64)))
        means = {key: float(np.mean([s[key] for s in stats])) for key in stats[0]}
        rows.append({"scale": scale, **means, "cpu_s_per_scene": (time.process_time() - start) / len(indices)})
        print(json.dumps(rows[-1]))
    result = {
        "command": "python benchmarks/guidance_sweep.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "out"),
        "anchors_spread": float(np.mean(np.linalg.norm(anchors.goals[:, None] - anchors.goals[None], axis=-1))),
        "scenes": len(indices),
        "samples_per_scene": len(goals),
        "rows": rows,
        "machine": machine(),
    }
    Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
