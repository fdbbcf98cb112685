"""`gendrive prefs ...`: preference data for the scene evaluator (anchors, guided scenes, pairs, judges)."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from gendrive.cli.data import progress_bar
from gendrive.models.hub import DEFAULT_PRETRAINED, PREFIX

app = typer.Typer(
    help="Preference data for the scene evaluator (paper §III-D): guided scenes towards K-means anchor goals, pairs "
    "filtered by plan discrepancy, collision and off-road, and judges for the rest, in one SQLite store.\n\n"
    "Examples:\n\n"
    "    gendrive prefs generate --cache runs/demo/cache --split val --checkpoint runs/demo/train --out runs/prefs\n\n"
    "    gendrive prefs pairs runs/prefs\n\n"
    "    gendrive prefs judge runs/prefs --judge rules\n\n"
    "    gendrive prefs info runs/prefs\n\n"
    "    gendrive prefs label runs/prefs -l ana -l ben",
    no_args_is_help=True,
)
console = Console()


def _workers(workers: int | None, ray: str | None) -> int:
    if ray and workers is not None:
        raise typer.BadParameter("give either --workers or --ray", param_hint="--ray")
    return 1 if ray else workers or os.cpu_count() or 1


def _fail(exc: Exception) -> typer.Exit:
    console.print(f"[red]error:[/red] {escape(str(exc))}")
    return typer.Exit(code=1)


def _write_result(path: Path, settings: dict[str, Any], summary: dict[str, Any]) -> None:
    """The command's settings and figures, next to the store (`<stage>.json`)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"settings": settings, "summary": summary}, indent=1, default=str) + "\n")
    tmp.replace(path)


def parse_steps(text: str, num_steps: int | None = None) -> tuple[int, ...] | None:
    """`all` -> None; `10-2` -> (10, ..., 2); `10,8,6` -> (10, 8, 6) (noise levels k, 1 <= k)."""
    if text.strip().lower() == "all":
        return None
    try:
        levels: set[int] = set()
        for part in text.split(","):
            if "-" in part:
                hi, lo = (int(v) for v in part.split("-"))
                levels.update(range(min(hi, lo), max(hi, lo) + 1))
            else:
                levels.add(int(part))
    except ValueError as exc:
        raise typer.BadParameter(
            f"{text!r}: give `all`, a range `10-2` or levels `10,8,6`", param_hint="--guide-steps"
        ) from exc
    if min(levels) < 1 or (num_steps is not None and max(levels) > num_steps):
        raise typer.BadParameter(f"noise levels must lie in 1 ... K, got {text!r}", param_hint="--guide-steps")
    return tuple(sorted(levels, reverse=True))


@app.command("generate")
def generate(
    cache: Path = typer.Option(..., "--cache", help="Sample cache the scenes come from.", exists=True),
    split: str = typer.Option(..., "--split", help="Its split to take scenes from (train or val)."),
    checkpoint: str = typer.Option(
        f"{PREFIX}{DEFAULT_PRETRAINED}",
        "--checkpoint",
        help="Generator: a training run, a checkpoint or pretrained:NAME.",
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Preference store folder (created; a previous run resumed)."),
    anchors: Path = typer.Option(
        None,
        "--anchors",
        help="Anchor file (anchors.json) to use [default: the store's, else K-means anew].",
        exists=True,
    ),
    clusters: int = typer.Option(32, "--clusters", "-k", min=2, help="K-means anchors (= samples per scene)."),
    anchor_cache: Path = typer.Option(None, "--anchor-cache", help="Cache the anchors come from [default: --cache]."),
    anchor_split: str = typer.Option("train", "--anchor-split", help="Its split the anchors come from."),
    anchor_seed: int = typer.Option(0, "--anchor-seed", help="Seed of the K-means++ seeding."),
    guidance_scale: float = typer.Option(1.0, "--guidance-scale", min=0.0, help="Guidance step size (x σ²_k)."),
    iterations: int = typer.Option(5, "--iterations", min=1, help="Guidance gradient steps per reverse step."),
    guide_steps: str = typer.Option("all", "--guide-steps", help="Noise levels with guidance: all, 10-2, 10,8,6."),
    scenes: int = typer.Option(None, "--scenes", "-n", min=1, help="Scenes: a seeded subset of the split [all]."),
    seed: int = typer.Option(0, "--seed", help="Seed of the generation noise and of the scene subset."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda or auto."),
    workers: int = typer.Option(None, "--workers", "-j", min=1, help="Worker processes [one per core]; 1 inline."),
    ray: str = typer.Option(None, "--ray", help="Ray cluster address (needs pip install 'gendrive[ray]')."),
    force: bool = typer.Option(False, "--force", help="Also generate from evaluation (benchmark) scenarios."),
    bench: list[Path] = typer.Option([], "--bench", help="More built benchmark folders whose scenes are refused."),
) -> None:
    """Generate S guided joint futures per scene (S = the anchors), sample j steered towards K-means anchor goal j,
    into a preference store; reports how close the ego endpoints get to their anchors and how diverse the plans are.
    A killed or repeated run resumes scene by scene; scenes of built benchmarks are refused unless --force.

    Examples:

        gendrive prefs generate --cache runs/demo/cache --split val --checkpoint runs/demo/train --out runs/prefs

        gendrive prefs generate --cache cache/womd --split val --checkpoint runs/base --out runs/prefs-womd
        --scenes 5000 --guidance-scale 2 --iterations 5 --guide-steps 10-2 -j 8
    """
    from gendrive.prefs.anchors import FILE, Anchors, compute_anchors
    from gendrive.prefs.generate import GenerateConfig, GuidanceConfig, run_generate

    workers = _workers(workers, ray)
    try:
        store_anchors = out / FILE
        if anchors is not None:
            chosen = Anchors.load(anchors)
        elif store_anchors.exists():
            chosen = Anchors.load(store_anchors)
            console.print(f"using the store's anchors ({escape(str(store_anchors))})")
        else:
            with console.status(f"K-means: {clusters} anchors from {anchor_cache or cache} ({anchor_split})"):
                chosen = compute_anchors(anchor_cache or cache, anchor_split, clusters, anchor_seed)
        guidance = GuidanceConfig(guidance_scale, iterations, parse_steps(guide_steps))
        config = GenerateConfig(str(cache), split, checkpoint, guidance, seed, scenes, device)
        with progress_bar("generate") as update:
            summary = run_generate(config, out, chosen, workers, ray, force, bench, progress=update)
    except (ValueError, RuntimeError, OSError) as exc:
        raise _fail(exc) from exc
    _write_result(out / "generate.json", {**asdict(config), "anchors": chosen.settings}, summary)
    table = Table(
        title=f"generated {summary['done']} scenes ({summary['skipped']} already stored, "
        f"{summary['failed']} failed) x {len(chosen)} samples"
    )
    table.add_column("figure")
    table.add_column("mean", justify="right")
    for name, value in summary["stats_mean"].items():
        table.add_row(name, f"{value:.3f}")
    table.add_row("anchor_spread (the anchors' own endpoint spread)", f"{summary['anchor_spread']:.3f}")
    console.print(table)
    if summary["failed"]:
        console.print(f"[yellow]{summary['failed']} scene(s) failed: `gendrive prefs info {escape(str(out))}`")
        raise typer.Exit(code=1)


@app.command("pairs")
def pairs(
    store: Path = typer.Argument(..., help="Preference store folder.", exists=True),
    count: int = typer.Option(50, "--pairs", "-p", min=1, help="Pairs drawn per scene (P)."),
    min_discrepancy: float = typer.Option(1.0, "--min-discrepancy", min=0.0, help="Drop plans closer than this [m]."),
    seed: int = typer.Option(0, "--seed", help="Seed of the draws."),
    workers: int = typer.Option(None, "--workers", "-j", min=1, help="Worker processes [one per core]; 1 inline."),
    ray: str = typer.Option(None, "--ray", help="Ray cluster address (needs pip install 'gendrive[ray]')."),
) -> None:
    """Draw P pairs per stored scene and filter them in the paper's order: plan discrepancy below the threshold drops
    a pair; exactly one side colliding or off road decides it; both failing drops it; the rest goes to the judges.
    Resumes scene by scene.

    Examples:

        gendrive prefs pairs runs/prefs

        gendrive prefs pairs runs/prefs --pairs 50 --min-discrepancy 1.0 -j 2
    """
    from gendrive.prefs.pairs import PairConfig, run_pairs
    from gendrive.train.preference_store import PreferenceStore

    workers = _workers(workers, ray)
    try:
        config = PairConfig(count, min_discrepancy, seed)
        with PreferenceStore.open(store) as opened, progress_bar("pairs") as update:
            summary = run_pairs(opened, config, workers, ray, progress=update)
    except (ValueError, RuntimeError, OSError) as exc:
        raise _fail(exc) from exc
    _write_result(store / "pairs.json", asdict(config), summary)
    table = Table(
        title=f"pairs of {summary['done']} scenes ({summary['skipped']} done before, {summary['failed']} failed)"
    )
    table.add_column("decided by")
    table.add_column("pairs", justify="right")
    for step, n in summary["pairs_by_step"].items():
        table.add_row(step, str(n))
    console.print(table)
    if summary["failed"]:
        raise typer.Exit(code=1)


@app.command("judge")
def judge(
    store: Path = typer.Argument(..., help="Preference store folder.", exists=True),
    name: str = typer.Option(
        "rules",
        "--judge",
        help="Judge: rules (nuPlan sub-scores), pdm (PDM-Closed's scorer) or vlm (a chat endpoint); people (human) "
        "label with `gendrive prefs label`.",
    ),
    tie_margin: float = typer.Option(
        None, "--tie-margin", min=0.0, help="rules, pdm: score differences up to this are ties [0.05]."
    ),
    option: list[str] = typer.Option(
        [],
        "--option",
        "-o",
        help="A judge option key=value (repeatable); vlm: base_url, model, api_key_env, no_key, cache_dir "
        "[STORE/vlm-cache], concurrency, timeout, retries, backoff, parse_retries, temperature, max_tokens, "
        "image_size, price_in, price_out (per 1k tokens).",
    ),
    labeller: str = typer.Option("auto", "--labeller", help="Name the labels are stored under."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Ask again about pairs labelled 'failed'."),
    workers: int = typer.Option(None, "--workers", "-j", min=1, help="Worker processes [one per core]; 1 inline."),
    ray: str = typer.Option(None, "--ray", help="Ray cluster address (needs pip install 'gendrive[ray]')."),
) -> None:
    """Label the pairs the filters left to the judges with one judge; labels are stored per judge and labeller, so
    several judges label the same pairs side by side. Resumes scene by scene.

    Examples:

        gendrive prefs judge runs/prefs --judge rules

        gendrive prefs judge runs/prefs --judge pdm --tie-margin 0.02 -j 2

        gendrive prefs judge runs/prefs --judge vlm -o base_url=https://api.openai.com/v1 -o model=gpt-4o
        -o api_key_env=OPENAI_API_KEY -o concurrency=8 -o price_in=0.0025 -o price_out=0.01 -j 1

        gendrive prefs judge runs/prefs --judge vlm -o base_url=http://127.0.0.1:8000/v1 -o model=qwen2-vl
        -o no_key=true --labeller qwen2-vl

    The vlm judge caches every answer (by a hash of the request) under STORE/vlm-cache unless -o cache_dir=...:
    a rerun makes no request; pairs it could not label are 'failed' with the reason (--retry-failed asks again).
    """
    from gendrive.data.options import parse_key_values
    from gendrive.prefs.judging import run_judge
    from gendrive.train.preference_store import PreferenceStore

    workers = _workers(workers, ray)
    try:
        options = parse_key_values(option)
        if tie_margin is not None:
            options["tie_margin"] = tie_margin
        if name == "vlm":
            options.setdefault("cache_dir", str((store / "vlm-cache").resolve()))
        with PreferenceStore.open(store) as opened, progress_bar(f"judge {name}") as update:
            summary = run_judge(opened, name, options, labeller, workers, ray, retry_failed, progress=update)
    except (ValueError, RuntimeError, OSError) as exc:
        raise _fail(exc) from exc
    _write_result(store / f"judge-{name}-{labeller}.json", {"judge": name, "labeller": labeller, **options}, summary)
    given = ", ".join(f"{k} {v}" for k, v in sorted(summary["labels"].items())) or "none"
    console.print(f"{name}/{labeller}: {summary['pairs']} pairs of {summary['scenes']} scenes; labels: {given}")
    if summary["failed"]:
        console.print(f"[yellow]{summary['failed']} scene(s) failed: `gendrive prefs info {escape(str(store))}`")
        raise typer.Exit(code=1)


@app.command("info")
def info(
    store: Path = typer.Argument(..., help="Preference store folder.", exists=True),
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON."),
) -> None:
    """What a preference store holds: scenes and generation figures, pairs per filter step, labels per judge and
    labeller (ties included), the agreement matrix between them, and failures per stage.

    Examples:

        gendrive prefs info runs/prefs

        gendrive prefs info runs/prefs --json
    """
    from gendrive.prefs.info import store_summary
    from gendrive.train.preference_store import PreferenceStore

    try:
        with PreferenceStore.open(store) as opened:
            summary = store_summary(opened)
    except (ValueError, RuntimeError, OSError) as exc:
        raise _fail(exc) from exc
    if as_json:
        typer.echo(json.dumps(summary, indent=1))
        return
    console.print(
        f"{escape(str(store))}: {summary['scenes']} scenes, {summary['samples']} samples, {summary['pairs']} pairs"
    )
    for name, value in summary["generation"].items():
        console.print(f"  {name}: {value:.3f}")
    steps = Table(title="pairs per filter step")
    steps.add_column("decided by")
    steps.add_column("pairs", justify="right")
    for step, n in summary["pairs_by_step"].items():
        steps.add_row(step, str(n))
    console.print(steps)
    labels = Table(title="labels per judge/labeller")
    for column in ("judge/labeller", "A", "B", "tie", "failed"):
        labels.add_column(column, justify="left" if column == "judge/labeller" else "right")
    labels.add_row(
        "filter (collision, off_road)", str(summary["filter_labels"]["A"]), str(summary["filter_labels"]["B"]), "", ""
    )
    for name, c in summary["labels"].items():
        labels.add_row(name, *(str(c[k]) for k in ("A", "B", "tie", "failed")))
    console.print(labels)
    names = list(summary["agreement"])
    if len(names) > 1:
        matrix = Table(title="agreement (share of common pairs with the same label; pairs; kappa)")
        matrix.add_column("")
        for n in names:
            matrix.add_column(n, justify="right")
        for a in names:
            cells = []
            for b in names:
                x = summary["agreement"][a][b]
                kappa = "-" if x["kappa"] is None else f"{x['kappa']:.2f}"
                cells.append("-" if x["agreement"] is None else f"{x['agreement']:.2f} ({x['pairs']}; {kappa})")
            matrix.add_row(a, *cells)
        console.print(matrix)
    for stage, n in summary["failures"].items():
        console.print(f"[yellow]{stage}: {n} failure(s)[/yellow]")


@app.command("label")
def label(
    store: Path = typer.Argument(..., help="Preference store folder.", exists=True),
    host: str = typer.Option("127.0.0.1", "--host", help="Interface to bind; any but loopback needs tokens."),
    port: int = typer.Option(8765, "--port", min=1, max=65535, help="Port to serve on."),
    labellers: list[str] = typer.Option(
        [], "--labeller", "-l", help="A labeller's name (repeatable); off loopback each gets a new token, printed."
    ),
    revoke: list[str] = typer.Option([], "--revoke", help="Revoke every token of this labeller and exit (repeatable)."),
    labels_per_pair: int = typer.Option(1, "--labels-per-pair", min=1, help="People to label each pair."),
    claim_ttl: float = typer.Option(300.0, "--claim-ttl", min=1.0, help="Seconds a shown pair stays reserved."),
    size: int = typer.Option(512, "--size", min=64, help="Side of each picture [px]."),
) -> None:
    """Serve the labelling page: one pair at a time, both sides' bird's-eye pictures and waypoints, keys A / B /
    = (tie) / S (skip) / U (undo); every answer goes to the store at once as a label of judge `human` under the
    labeller's name, and two people labelling at once never get the same pair. Bound to 127.0.0.1 by default
    (labellers named in the address); bound to any other interface every request needs the labeller's token.

    Examples:

        gendrive prefs label runs/prefs                     # then open http://127.0.0.1:8765/

        gendrive prefs label runs/prefs -l ana -l ben       # only these names, one address each

        gendrive prefs label runs/prefs --host 0.0.0.0 -l ana -l ben --labels-per-pair 2

        gendrive prefs label runs/prefs --revoke ben        # ben's tokens stop working at once
    """
    import socket

    from gendrive.prefs.label_server import LabelSettings, create_app, is_loopback, serve
    from gendrive.train import labeller_tokens
    from gendrive.train.label_queue import check_labeller_name
    from gendrive.train.preference_store import PreferenceStore

    try:
        for name in (*labellers, *revoke):
            check_labeller_name(name)
        if revoke:
            with PreferenceStore.open(store) as opened:
                for name in revoke:
                    console.print(f"{name}: {labeller_tokens.revoke(opened, name)} token(s) revoked")
            return
        require_token = not is_loopback(host)
        if require_token and not labellers:
            raise ValueError(f"bound to {host} the page needs tokens: name the labellers with --labeller NAME")
        settings = LabelSettings(store, require_token, tuple(labellers) or None, labels_per_pair, claim_ttl, size)
        web = create_app(settings)
        if web.state.counts["pairs"] == 0:
            raise ValueError(f"{store}: no pairs left to the judges; run `gendrive prefs pairs {store}` first")
        shown = socket.gethostname() if host in ("0.0.0.0", "::") else host
        base = f"http://{f'[{shown}]' if ':' in shown else shown}:{port}/"
        if require_token:
            with PreferenceStore.open(store) as opened:
                addresses = {name: f"{base}?token={labeller_tokens.issue(opened, name)}" for name in labellers}
        else:
            addresses = {name: f"{base}?labeller={name}" for name in labellers} or {"anyone": base}
    except (ValueError, RuntimeError, OSError) as exc:
        raise _fail(exc) from exc
    counts = web.state.counts
    console.print(f"{escape(str(store))}: {counts['pairs']} pairs to label ({counts['scenes']} scene(s))")
    for name, address in addresses.items():
        console.print(f"  {escape(name)}: {escape(address)}", soft_wrap=True)
    if require_token:
        console.print("each address holds its labeller's token; `--revoke NAME` ends it")
    serve(web, host, port)
