"""The labelling page of `gendrive prefs label`: people judging the pairs of a preference store in a browser.

A FastAPI app (`create_app`, served by uvicorn: `serve`) with one page (`label_page/index.html`, package data) and
a small JSON API under `/api`. The page shows one pair at a time: the two sides' bird's-eye pictures side by side
and their ego plans as waypoints (`gendrive.prefs.pair_view`, the pictures and numbers the `vlm` judge gets), the
labeller's name and their progress; keys A / B / = (tie) / S (skip) answer, U undoes the latest answer. Every
answer is written to the store at once (`gendrive.train.label_queue.LabelQueue`: the pair was claimed for that
labeller in one transaction, so two people never get the same pair; a claim expires, so a closed page blocks
nobody for long; the page also gives its pair back when it is closed).

Access: bound to a loopback address (the default, 127.0.0.1) the page trusts its machine's users and takes the
labeller's name from the URL (`?labeller=NAME`, restricted to `labellers` when given), and it answers only
requests addressed to a loopback host name (a web page elsewhere cannot reach it by DNS rebinding). Bound to any
other interface it needs a token (`require_token`; `gendrive.train.labeller_tokens`): every request, the page
included, without one gets 401 and with an unknown or revoked one 403; the token names the labeller. The app
serves its page and the API's JSON only, never a file by path: the pictures travel inside the JSON as data URLs.

API (labeller from the token, else from `?labeller=`):

* `POST /api/next`: the labeller's pair (claimed or renewed) with pictures and waypoints, or `pair: null` when
  none is left, and the progress;
* `POST /api/answer` `{"pair_id": int, "answer": "A" | "B" | "tie" | "skip"}`: 409 when the pair is not theirs
  (their claim expired and it went to somebody else; nothing recorded);
* `POST /api/undo`: removes their latest answer (its pair comes back on the next `/api/next`);
* `POST /api/release`: gives their pair back; `GET /api/progress`.
"""

from __future__ import annotations

import base64
import dataclasses
import ipaddress
import threading
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import uvicorn
from fastapi import Depends, FastAPI, HTTPException, Query, Request
from fastapi.responses import HTMLResponse, JSONResponse
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool
from starlette.middleware.trustedhost import TrustedHostMiddleware

from gendrive.prefs.jobs import SceneTask, load_scene
from gendrive.prefs.pair_view import WAYPOINT_FIELDS, plan_waypoints, render_pair_images
from gendrive.train import labeller_tokens
from gendrive.train.label_queue import CLAIM_TTL, ClaimError, LabelQueue, check_labeller_name
from gendrive.train.preference_store import CONTEXT, PreferenceStore, StoreError

#: the page, inside this package
PAGE = ("label_page", "index.html")
#: host names a loopback-bound page answers to
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1", "[::1]")
#: rendered pairs kept in memory
KEEP_RENDERED = 256


def is_loopback(host: str) -> bool:
    """Whether binding to `host` keeps the page on this machine (`localhost` or a loopback address)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class LabelSettings:
    """How the page runs.

    Attributes:
        store: the preference store folder.
        require_token: admit only requests with a live labeller token (any non-loopback binding).
        labellers: the names that may label without a token (None: any valid name).
        labels_per_pair: how many people label each pair.
        claim_ttl: seconds a handed-out pair stays reserved [s].
        size_px: side of each picture [px].
    """

    store: Path
    require_token: bool = False
    labellers: tuple[str, ...] | None = None
    labels_per_pair: int = 1
    claim_ttl: float = CLAIM_TTL
    size_px: int = 512


def check_store(root: Path) -> dict[str, int]:
    """Open the store and check that its scenes are of its feature config; the counts of pairs and scenes.

    Raises:
        StoreError: no store, or not a readable one (from `PreferenceStore.open`), or a scene file whose arrays
            have other shapes than the store's feature config gives (a scene of another feature config).
        ReadError: a scene file missing or changed.
    """
    with PreferenceStore.open(root) as store:
        scenes = store.scenes()
        if scenes:
            arrays = store.scene_arrays(scenes[0])
            f = store.feature_config
            wanted = {CONTEXT + key: shape for key, shape in f.shapes().items()}
            wanted["states"] = (scenes[0].num_samples, f.num_predicted, f.future_steps, f.future_dim)
            wrong = [
                f"{key} {arrays[key].shape if key in arrays else 'missing'} (config: {shape})"
                for key, shape in wanted.items()
                if key not in arrays or arrays[key].shape != shape
            ]
            if wrong:
                raise StoreError(
                    f"{root / scenes[0].file}: scene {scenes[0].key!r} is not of the store's feature config: "
                    f"{'; '.join(wrong)}; the scene comes from a store of another feature config"
                )
        return {"scenes": len(scenes), "pairs": len(store.pairs(decided_by="judge"))}


class Answer(BaseModel):
    """The body of `POST /api/answer`."""

    pair_id: int
    answer: Literal["A", "B", "tie", "skip"]


def _data_url(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode()


def _rounded(waypoints: np.ndarray) -> list[list[float]]:
    return [[round(float(v), 3) for v in row] for row in waypoints]


def create_app(settings: LabelSettings) -> FastAPI:
    """The labelling app (module docstring); the store is checked first (`check_store`: its counts are kept as
    `app.state.counts`)."""
    root = Path(settings.store)
    counts = check_store(root)
    page = resources.files("gendrive.prefs").joinpath(*PAGE).read_text(encoding="utf-8")
    app = FastAPI(title="gendrive labelling page", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.counts = counts

    def queue(store: PreferenceStore) -> LabelQueue:
        return LabelQueue(store, settings.labels_per_pair, settings.claim_ttl)

    render_lock = threading.Lock()  # `load_scene` keeps decoded scenarios in a per-process cache

    @lru_cache(maxsize=KEEP_RENDERED)
    def pair_view(pair_id: int) -> dict[str, Any]:
        """A pair's pictures and waypoints (rendered once, kept for the next labeller)."""
        with PreferenceStore.open(root) as store:
            pair = store.pairs(pair_id=pair_id)[0]
            [row] = store.scenes([pair.scene_id])
            task = SceneTask(str(root), row, store.scenario_payload(row.scenario_id), store.feature_config)
        with render_lock:
            scene = load_scene(task)
            image_a, image_b = render_pair_images(scene, pair.a, pair.b, settings.size_px)
            waypoints = {"A": _rounded(plan_waypoints(scene, pair.a)), "B": _rounded(plan_waypoints(scene, pair.b))}
        return {
            "pair_id": pair.pair_id,
            "scene": scene.key,
            "samples": {"A": pair.a, "B": pair.b},
            "discrepancy": round(pair.discrepancy, 3),
            "images": {"A": _data_url(image_a), "B": _data_url(image_b)},
            "fields": list(WAYPOINT_FIELDS),
            "waypoints": waypoints,
        }

    def labeller(request: Request, labeller: str | None = Query(None)) -> str:
        """Who is asking: the token's labeller, else the `labeller` query parameter."""
        named = getattr(request.state, "labeller", None)
        if named is not None:
            if labeller not in (None, named):
                raise HTTPException(403, f"this token belongs to {named!r}, not {labeller!r}")
            return named
        if labeller is None:
            raise HTTPException(400, "say who is labelling: add ?labeller=NAME to the address")
        try:
            check_labeller_name(labeller)
        except ValueError as exc:
            raise HTTPException(400, str(exc)) from exc
        if settings.labellers is not None and labeller not in settings.labellers:
            raise HTTPException(403, f"{labeller!r} is not one of this page's labellers {list(settings.labellers)}")
        return labeller

    def progress(q: LabelQueue, name: str) -> dict[str, Any]:
        return {"labeller": name, **dataclasses.asdict(q.progress(name))}

    @app.get("/", response_class=HTMLResponse)
    def index() -> HTMLResponse:
        return HTMLResponse(page, headers={"Cache-Control": "no-store", "Referrer-Policy": "no-referrer"})

    @app.post("/api/next")
    def next_pair(name: str = Depends(labeller)) -> dict[str, Any]:
        with PreferenceStore.open(root) as store:
            q = queue(store)
            pair = q.claim(name)
            done = progress(q, name)
        return {"pair": None if pair is None else pair_view(pair.pair_id), "progress": done}

    @app.post("/api/answer")
    def answer(body: Answer, name: str = Depends(labeller)) -> dict[str, Any]:
        with PreferenceStore.open(root) as store:
            q = queue(store)
            try:
                q.answer(name, body.pair_id, body.answer)
            except ClaimError as exc:
                raise HTTPException(409, str(exc)) from exc
            return {"progress": progress(q, name)}

    @app.post("/api/undo")
    def undo(name: str = Depends(labeller)) -> dict[str, Any]:
        with PreferenceStore.open(root) as store:
            q = queue(store)
            undone = q.undo(name)
            return {
                "undone": None if undone is None else {"pair_id": undone[0], "answer": undone[1]},
                "progress": progress(q, name),
            }

    @app.post("/api/release")
    def release(name: str = Depends(labeller)) -> dict[str, Any]:
        with PreferenceStore.open(root) as store:
            queue(store).release(name)
        return {"released": True}

    @app.get("/api/progress")
    def current_progress(name: str = Depends(labeller)) -> dict[str, Any]:
        with PreferenceStore.open(root) as store:
            return progress(queue(store), name)

    if settings.require_token:

        def token_labeller(token: str) -> str | None:
            with PreferenceStore.open(root) as store:
                return labeller_tokens.labeller_of(store, token)

        @app.middleware("http")
        async def require_token(request: Request, call_next):
            header = request.headers.get("authorization", "")
            token = header[7:].strip() if header.lower().startswith("bearer ") else request.query_params.get("token")
            if not token:
                return JSONResponse(
                    {"detail": "a labeller token is needed: open the address `gendrive prefs label` printed"},
                    status_code=401,
                    headers={"WWW-Authenticate": "Bearer"},
                )
            name = await run_in_threadpool(token_labeller, token)
            if name is None:
                return JSONResponse({"detail": "unknown or revoked labeller token"}, status_code=403)
            request.state.labeller = name
            return await call_next(request)

    else:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(LOOPBACK_NAMES))
    return app


def serve(app: FastAPI, host: str, port: int) -> None:
    """Serve `app` on `host`:`port` with uvicorn until interrupted."""
    uvicorn.run(app, host=host, port=port, log_level="warning")
