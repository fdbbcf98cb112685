"""Planning latency of the Gen-Drive generator at paper size, next to a plain-PyTorch stack of the same sizes.

One plan = encode once + K denoising steps for S scenes (`GenDrive.generate`), on a full paper-size sample
(N = 100 agents, M = 350 polylines, all valid), for S = 1 and S = 16. The reference, `PlainStack`, has the same
widths, depths, token counts and sampling loop written the textbook way with `nn.MultiheadAttention`: no relative
poses, no neighbourhoods (every token attends to all tokens), and nothing cached, so each denoising step projects
the scene encoding C into keys and values again for every sample (the S samples are a batch of S query sets,
C repeated S times). Both are timed in the same process, alternately, `--repeats` times: best and median wall
time and best CPU time of this process, and their ratios (what the README quotes). Also measured: the encoder and
one denoising step alone, FLOPs per plan (`torch.utils.flop_counter.FlopCounterMode`: matmuls and attention;
elementwise work is not counted) and the achieved FLOP/s against the machine's dense matmul throughput, and, with
`--compile`, `torch.compile` of the encoder and the denoiser (its compile time too), and with `--int8`, dynamic int8
quantisation of the Linear layers (`torch.ao.quantization.quantize_dynamic`, fbgemm's VNNI kernels). Machine facts
(`lscpu` model and flags, load average before and after) are written with the figures to
`benchmarks/results/model_latency.json`.

    python benchmarks/model_latency.py                          # CPU, and CUDA when available
    python benchmarks/model_latency.py --device cpu --threads 1 --compile   # one thread, and torch.compile
    python benchmarks/model_latency.py --device cpu --threads 1 --int8 --out benchmarks/results/model_latency_int8.json
    python benchmarks/model_latency.py --device cuda --repeats 20
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor, nn
from torch.utils.flop_counter import FlopCounterMode

from gendrive.features import FeatureConfig, FutureFeature
from gendrive.models import DiffusionSchedule, GenDrive, ModelConfig, Unicycle, state_from_history
from gendrive.models.generator import autocast_for
from gendrive.models.layers import MLP
from gendrive.testing import random_batch
from machine_facts import cpu_facts

RESULTS = Path(__file__).resolve().parent / "results"


class PlainBlock(nn.Module):
    """Pre-LN residual block: `nn.MultiheadAttention` to each memory in turn (self-attention when None), then an MLP.

    Args:
        d_model: D.
        num_heads: heads.
        memories: how many attention sub-layers.
    """

    def __init__(self, d_model: int, num_heads: int, memories: int):
        super().__init__()
        self.norms = nn.ModuleList(nn.LayerNorm(d_model) for _ in range(memories))
        self.attns = nn.ModuleList(nn.MultiheadAttention(d_model, num_heads, batch_first=True) for _ in range(memories))
        self.ln_mlp = nn.LayerNorm(d_model)
        self.mlp = MLP(d_model, 4 * d_model, d_model)

    def forward(self, x: Tensor, memories: list[tuple[Tensor | None, Tensor]]) -> Tensor:
        """x (R, T, D) -> (R, T, D); memories: per sub-layer (keys (R, L, D), None: x itself; (R, L) bool valid)."""
        for norm, attn, (memory, valid) in zip(self.norms, self.attns, memories, strict=True):
            h = norm(x)
            kv = h if memory is None else memory
            x = x + attn(h, kv, kv, key_padding_mask=~valid, need_weights=False)[0]
        return x + self.mlp(self.ln_mlp(x))


class PlainStack(nn.Module):
    """The latency reference: Gen-Drive's sizes and sampling loop with plain attention layers.

    Encoder: one self-attention block over each agent's history, a point MLP and max-pool per polyline, then
    `encoder_layers` self-attention blocks over all N + M tokens. Denoiser (run K times per plan): the same input
    features as `gendrive.models.Denoiser`, then `decoder_layers` blocks of agent self-attention, agent-scene
    cross-attention (to all N + M tokens) and ego-route cross-attention; the queries of the S samples form a batch
    of B S rows, each with its own copy of C.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        D, H, f = config.d_model, config.num_heads, config.features
        self.model_config = config
        self.history_embed = nn.Linear(7, D)
        self.history = PlainBlock(D, H, 1)
        self.point = nn.Sequential(nn.Linear(3, D // 2), nn.ReLU(), nn.Linear(D // 2, D))
        self.encoder = nn.ModuleList(PlainBlock(D, H, 1) for _ in range(config.encoder_layers))
        self.embed = MLP(f.future_steps * 7, D, D)
        self.noise_level = nn.Embedding(config.diffusion_steps + 1, D)
        self.agent_blocks = nn.ModuleList(PlainBlock(D, H, 2) for _ in range(config.decoder_layers))
        self.ln_route = nn.ModuleList(nn.LayerNorm(D) for _ in range(config.decoder_layers))
        self.route_attn = nn.ModuleList(
            nn.MultiheadAttention(D, H, batch_first=True) for _ in range(config.decoder_layers)
        )
        self.head = MLP(D, D, f.future_steps * 2)
        self.dynamics = Unicycle(f.future_interval, config.integration_dt)
        self.schedule = DiffusionSchedule(
            config.diffusion_steps, config.cosine_offset, config.max_beta, config.clip_sample
        )

    def polylines(self, points: Tensor, valid: Tensor) -> Tensor:
        """(B, M, N_p, 3), (B, M, N_p) -> (B, M, D), max over valid points."""
        return self.point(points).masked_fill(~valid.unsqueeze(-1), -1e4).amax(dim=-2)

    def encode(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """-> C (B, L, D), valid (B, L), route tokens (B, R, D), route valid (B, R)."""
        agents, agents_valid = batch["agents"].float(), batch["agents_valid"].bool()
        B, N = agents.shape[:2]
        history_valid = agents_valid.flatten(0, 1) | ~agents_valid.flatten(0, 1).any(-1, keepdim=True)
        x = self.history(self.history_embed(agents.flatten(0, 1)), [(None, history_valid)])[:, -1].view(B, N, -1)
        map_valid = batch["map_valid"].bool()
        tokens = torch.cat([x, self.polylines(batch["map_points"].float(), map_valid)], dim=1)
        valid = torch.cat([agents_valid[:, :, -1], map_valid.any(-1)], dim=1)
        for layer in self.encoder:
            tokens = layer(tokens, [(None, valid)])
        route_valid = batch["route_valid"].bool()
        return tokens, valid, self.polylines(batch["route_points"].float(), route_valid), route_valid.any(-1)

    def denoise(self, scene: tuple[Tensor, Tensor, Tensor, Tensor], current: Tensor, noisy: Tensor, k: int) -> Tensor:
        """One denoising step: a_k (B, S, N_a, T_f, 2) -> â_0, every memory projected anew for every sample."""
        cfg, F_ = self.model_config, FutureFeature
        tokens, valid, route, route_valid = scene
        B, S, N, T, _ = noisy.shape
        start = torch.zeros_like(current)
        start[..., F_.SPEED] = current[..., F_.SPEED]
        local = self.dynamics.rollout(start.unsqueeze(1), noisy)
        heading = local[..., F_.HEADING : F_.HEADING + 1]
        xy, speed = local[..., [F_.X, F_.Y]] / cfg.position_scale, local[..., [F_.SPEED]] / cfg.speed_scale
        feats = torch.cat([noisy, xy, heading.cos(), heading.sin(), speed], dim=-1)  # (B, S, N_a, T_f, 7)
        level = self.noise_level(torch.full((B,), k, dtype=torch.long, device=noisy.device))
        x = (self.embed(feats.flatten(-2)) + tokens[:, None, :N] + level[:, None, None]).flatten(0, 1)  # (B S, N, D)
        agent_valid = valid[:, :N].repeat_interleave(S, 0)
        memory = tokens.repeat_interleave(S, 0), valid.repeat_interleave(S, 0)
        route_memory = route.repeat_interleave(S, 0)
        route_mask = ~(route_valid | ~route_valid.any(-1, keepdim=True)).repeat_interleave(S, 0)
        for block, ln_route, route_attn in zip(self.agent_blocks, self.ln_route, self.route_attn, strict=True):
            x = block(x, [(None, agent_valid), memory])
            ego = route_attn(
                ln_route(x[:, :1]), route_memory, route_memory, key_padding_mask=route_mask, need_weights=False
            )[0]
            x = torch.cat([x[:, :1] + ego, x[:, 1:]], dim=1)
        return self.head(x).view(B, S, N, T, 2)

    def generate(self, batch: dict[str, Tensor], num_samples: int, generator: torch.Generator) -> Tensor:
        """S samples of joint actions (B, S, N_a, T_f, 2), through the same `DiffusionSchedule.sample` loop."""
        f = self.model_config.features
        with torch.inference_mode(), autocast_for(batch["agents"].device):
            scene = self.encode(batch)
            current = state_from_history(batch["agents"][:, : f.num_predicted].float())
            shape = (current.shape[0], num_samples, f.num_predicted, f.future_steps, 2)
            return self.schedule.sample(
                lambda a, k: self.denoise(scene, current, a, k).float(), shape, generator, current.device
            ).sample


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def measure(fn: Callable[[], object], device: torch.device) -> tuple[float, float]:
    """(wall, CPU) seconds of one call (CPU: this process, all threads)."""
    sync(device)
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    sync(device)
    return time.perf_counter() - wall, time.process_time() - cpu


def best_of(fns: dict[str, Callable[[], object]], device: torch.device, repeats: int, warmup: int = 1) -> dict:
    """Run the functions alternately `repeats` times (after `warmup` rounds): best and median times of each [ms]."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            runs[name].append(measure(fn, device))
    return {
        name: {
            "best_wall_ms": 1e3 * min(w for w, _ in r),
            "best_cpu_ms": 1e3 * min(c for _, c in r),
            "median_wall_ms": 1e3 * statistics.median(w for w, _ in r),
        }
        for name, r in runs.items()
    }


def ratios(new: dict, old: dict) -> dict[str, float]:
    """Best wall and best CPU time of `new` over `old` (`best_of` entries)."""
    return {
        key: new[f"best_{part}_ms"] / old[f"best_{part}_ms"]
        for key, part in (("ratio_wall", "wall"), ("ratio_cpu", "cpu"))
    }


def matmul_peak(device: torch.device, dtype: torch.dtype) -> float:
    """Measured dense matmul throughput [FLOP/s] of this device (4096^2 on GPU, 2048^2 on CPU)."""
    n = 4096 if device.type == "cuda" else 2048
    a, b = torch.randn(n, n, device=device, dtype=dtype), torch.randn(n, n, device=device, dtype=dtype)
    t = best_of({"mm": lambda: a @ b}, device, repeats=5)["mm"]["best_wall_ms"] / 1e3
    return 2 * n**3 / t


def flops_of(fn: Callable[[], object]) -> int:
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops()


def bench_device(device: torch.device, repeats: int, samples: list[int], compile_: bool, int8: bool) -> dict:
    torch.manual_seed(0)
    config = ModelConfig.paper()
    model = GenDrive(config).to(device).eval()
    plain = PlainStack(config).to(device).eval()
    f = config.features
    batch = {
        k: v.to(device)
        for k, v in random_batch(f, 1, seed=0, num_agents=f.num_agents, num_polylines=f.num_map_polylines).items()
    }
    result: dict = {"device": torch.cuda.get_device_name(device) if device.type == "cuda" else cpu_facts()["model"]}
    with torch.inference_mode(), autocast_for(device):
        encoding = model.encoder(batch)
        current = state_from_history(batch["agents"][:, : f.num_predicted].float())
        ctx = model.denoiser.prepare(encoding, current)
        parts = {"encoder": lambda: model.encoder(batch), "prepare": lambda: model.denoiser.prepare(encoding, current)}
        for S in samples:
            noisy = torch.randn(1, S, f.num_predicted, f.future_steps, 2, device=device)
            parts[f"denoise_step_S{S}"] = lambda noisy=noisy: model.denoiser(ctx, noisy, 5)
        result["parts"] = best_of(parts, device, repeats)

    def plans(S: int) -> dict[str, Callable[[], object]]:
        gen = torch.Generator(device=device)

        def ours() -> object:
            return model.generate(batch, num_samples=S, generator=gen.manual_seed(0))

        def reference() -> object:
            return plain.generate(batch, S, gen.manual_seed(0))

        return {"gendrive": ours, "plain": reference}

    peak = matmul_peak(device, torch.bfloat16 if device.type == "cuda" else torch.float32)
    result["matmul_peak_gflops_per_s"] = peak / 1e9
    for S in samples:
        fns = plans(S)
        entry = best_of(fns, device, repeats)
        for name, fn in fns.items():
            entry[name]["flops"] = flops_of(fn)
            entry[name]["fraction_of_matmul_peak"] = entry[name]["flops"] / (entry[name]["best_wall_ms"] / 1e3) / peak
        entry.update(ratios(entry["gendrive"], entry["plain"]))
        entry["ratio_median_wall"] = entry["gendrive"]["median_wall_ms"] / entry["plain"]["median_wall_ms"]
        result[f"plan_S{S}"] = entry
    if compile_:
        result["compiled"] = bench_compiled(model, batch, device, repeats, samples)
    if int8:
        result["int8"] = bench_int8(model, batch, repeats, samples)
    return result


def bench_compiled(model: GenDrive, batch: dict[str, Tensor], device: torch.device, repeats: int, samples: list[int]):
    """`torch.compile` (static shapes, `nn.Module.compile` of the encoder and the denoiser of a copy of `model`),
    against the eager model, in the same run; the first plan of each S includes the compilation."""
    compiled = GenDrive(model.config).to(device).eval()
    compiled.load_state_dict(model.state_dict())
    compiled.encoder.compile(dynamic=False)
    compiled.denoiser.compile(dynamic=False)
    gen = torch.Generator(device=device)
    out: dict = {}
    for S in samples:
        fns = {
            name: lambda m=m, S=S: m.generate(batch, num_samples=S, generator=gen.manual_seed(0))
            for name, m in (("eager", model), ("compiled", compiled))
        }
        out[f"compile_s_S{S}"] = measure(fns["compiled"], device)[0]
        entry = best_of(fns, device, repeats)
        entry.update(ratios(entry["compiled"], entry["eager"]))
        out[f"plan_S{S}"] = entry
    return out


def bench_int8(model: GenDrive, batch: dict[str, Tensor], repeats: int, samples: list[int]) -> dict:
    """Dynamic int8 quantisation (weights int8 per tensor, activations quantised per call) of a copy of `model`'s
    Linear layers, against the eager fp32 model in the same run (CPU only), and how far its scenes move under the same
    generator: the largest distance between the generated positions of any agent at any step [m] (the weights are
    random, so this says only that the quantised chain stays a chain, not what a trained model would lose).

    The output layer of the encoder's relation MLP stays fp32: `FactoredRelations` multiplies with its weight
    directly instead of calling it."""
    from torch.ao.quantization import default_dynamic_qconfig, quantize_dynamic

    factored = "relation.mlp.3"
    spec = {
        name: default_dynamic_qconfig
        for name, module in model.named_modules()
        if isinstance(module, nn.Linear) and not name.endswith(factored)
    }
    quantized = quantize_dynamic(copy.deepcopy(model), spec, dtype=torch.qint8)
    gen = torch.Generator()
    out: dict = {"quantized_linears": len(spec)}
    for S in samples:
        fns = {
            name: lambda m=m, S=S: m.generate(batch, num_samples=S, generator=gen.manual_seed(0))
            for name, m in (("fp32", model), ("int8", quantized))
        }
        entry = best_of(fns, torch.device("cpu"), repeats)
        entry.update(ratios(entry["int8"], entry["fp32"]))
        reference, approximate = (fn().states[..., :2] for fn in fns.values())
        entry["max_position_difference_m"] = float(torch.linalg.vector_norm(approximate - reference, dim=-1).max())
        entry["max_distance_travelled_m"] = float(torch.linalg.vector_norm(reference[..., -1, :], dim=-1).max())
        out[f"plan_S{S}"] = entry
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--samples", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile (minutes of compiling)")
    parser.add_argument("--int8", action="store_true", help="also time dynamic int8 Linear layers (CPU)")
    parser.add_argument("--out", type=Path, default=RESULTS / "model_latency.json")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    devices = ["cpu", "cuda"] if args.device == "auto" else [args.device]
    devices = [d for d in devices if d == "cpu" or torch.cuda.is_available()]
    model = GenDrive(ModelConfig.paper())
    machine = {
        "platform": platform.platform(),
        "cpu": cpu_facts(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "load_average_before": os.getloadavg(),
    }
    results = {
        d: bench_device(torch.device(d), args.repeats, args.samples, args.compile, args.int8 and d == "cpu")
        for d in devices
    }
    machine["load_average_after"] = os.getloadavg()
    report = {
        "command": "python benchmarks/model_latency.py " + " ".join(sys.argv[1:]),
        "machine": machine,
        "config": "paper",
        "sizes": FeatureConfig().shapes(),
        "parameters": {
            "total": model.num_parameters(),
            "encoder": sum(p.numel() for p in model.encoder.parameters()),
            "denoiser": sum(p.numel() for p in model.denoiser.parameters()),
        },
        "diffusion_steps": model.config.diffusion_steps,
        "repeats": args.repeats,
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report["results"], indent=2))


if __name__ == "__main__":
    main()
