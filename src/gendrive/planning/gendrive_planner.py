"""The Gen-Drive planner (§III-A, §IV "Closed-loop Planning Test"): plan by generating future scenes.

At every replanning step (`GenDrivePlanner.plan`):

1. featurize the observation at the current step, with the feature config the model was trained on
   (`ObservationFeaturizer`);
2. encode the scene once and
3. sample S joint futures of the N_a nearest agents in one batch, from one encoding (`GenDrive.generate`);
4. roll them out through the dynamics model f (inside `generate`: states every 0.5 s and the ego's every 0.1 s);
5. choose one ego plan: the only one when S = 1 (the paper's "single"), else by a documented rule
   (`gendrive.planning.plan_selection`: the PDM score by default, the paper's "Multiple + PDM"; `learned`, the
   scene evaluator's score of the S scenes, "Multiple + Learned");
6. convert it to the simulator's `Trajectory`: global frame, rear axle, every 0.1 s for T_f x 0.5 s = 5 s,
   starting at the ego now (`gendrive.planning.ego_plans`).

The model comes from a published checkpoint (`pretrained:NAME`), a run directory (its newest checkpoint) or a
checkpoint (`model.safetensors` + the saved `config.json`). It runs under `torch.inference_mode` on CUDA when
available (bf16 autocast there), else on CPU.
The noise of each plan is drawn from a CPU generator seeded by (seed, scenario id, step), so a plan does not
depend on the device, on which scenarios were planned before, or on the process that plans it. With
`noise="scenario"` the step is left out of the seed: every replanning step of a scenario draws the same a_K and
step noises (common random numbers), so consecutive plans differ only through the observation; each plan is still
an exact sample of the model (the paper does not say how the noise of successive plans relates).
"""

from __future__ import annotations

import multiprocessing
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gendrive.control.trajectory import Trajectory
from gendrive.data.scenario import Scenario
from gendrive.features.frames import heading_to_global, to_global
from gendrive.features.spec import FutureFeature
from gendrive.models.dynamics import state_from_history
from gendrive.models.evaluator import check_generator, generator_config
from gendrive.models.generator import GenDrive, Generation
from gendrive.planning.base import MIN_PLAN_HORIZON_S, Planner, PlannerInput
from gendrive.planning.ego_plans import check_plan_start, ego_plans_to_trajectories
from gendrive.planning.observation_features import ObservationFeaturizer, ObservationSample
from gendrive.planning.plan_selection import GeneratedScenes, PlanSelector, Selection, check_rule, make_selector
from gendrive.train.checkpoint import resolve_checkpoint


@dataclass(frozen=True)
class GenDrivePlannerConfig:
    """Settings of the Gen-Drive planner (saved with evaluation results through the planner options).

    Attributes:
        checkpoint: a training run directory (its newest checkpoint is used) or a checkpoint directory.
        samples: S, scenes generated per plan (1: the paper's "single"; the paper's "multiple" is 16).
        select: rule choosing among S > 1 plans: `pdm`, `medoid` or `learned` (`gendrive.planning.plan_selection`).
        seed: seed of the generation noise.
        device: `auto` (CUDA when available), `cpu` or `cuda`.
        threads: torch CPU threads to use; None: 1 in a worker process (one planner per core, as `gendrive eval
            -j N` runs them), torch's own setting in the main process.
        noise: `step` (fresh noise at every replanning step) or `scenario` (the same noise at every step of a
            scenario, see the module docstring).
        evaluator: the scene evaluator of `select=learned` (a `gendrive train reward` run or checkpoint, or
            `pretrained:NAME`), trained on scenes of a generator with this checkpoint's config.
        temperature: τ, scales the noise of every reverse step (1, the default: exact samples of the model; τ < 1,
            low-temperature sampling, is not in the paper; `gendrive.models.diffusion.DiffusionSchedule.step`).
    """

    checkpoint: str
    samples: int = 1
    select: str = "pdm"
    seed: int = 0
    device: str = "auto"
    threads: int | None = None
    noise: str = "step"
    evaluator: str | None = None
    temperature: float = 1.0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class GenDrivePlan:
    """What one planning step produced (kept on the planner as `last_plan`, for inspection and reports).

    Attributes:
        step: the scenario step planned at.
        frame: (3,) the ego frame (global x, y [m], heading [rad]).
        agent_index: (N_a,) scenario agent row of each generated agent, -1 for padding.
        scenes_xy: (S, N_a, T_f, 2) generated positions every 0.5 s, global frame [m]; NaN for padding.
        scenes_heading: (S, N_a, T_f) generated headings, global [rad]; NaN for padding.
        plans: the S ego plans as rear-axle trajectories, arrays (S, T_f x 5 + 1).
        selection: the chosen plan and the rule's scores.
    """

    step: int
    frame: np.ndarray
    agent_index: np.ndarray
    scenes_xy: np.ndarray
    scenes_heading: np.ndarray
    plans: Trajectory
    selection: Selection

    @property
    def trajectory(self) -> Trajectory:
        """The chosen plan."""
        i, p = self.selection.index, self.plans
        return Trajectory(p.times, p.x[i], p.y[i], p.heading[i], p.speed[i])


#: values of the planner's `noise` option
NOISE_MODES = ("step", "scenario")


def plan_generator(seed: int, scenario_id: str, step: int | None) -> torch.Generator:
    """The CPU generator of one plan's noise, a function of (seed, scenario id, step) only (step None: of the
    scenario only, the same at every step)."""
    entropy = [seed, zlib.crc32(scenario_id.encode())] + ([] if step is None else [step])
    return torch.Generator().manual_seed(int(np.random.SeedSequence(entropy).generate_state(1)[0]))


def pick_device(name: str) -> torch.device:
    """`auto` -> CUDA when available, else CPU; otherwise the named device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class GenDrivePlanner(Planner):
    """See the module docstring. Options are the fields of `GenDrivePlannerConfig`. Registered as `gendrive`
    (lazily, in `gendrive.planning`).

    Example:
        >>> planner = get_planner("gendrive", checkpoint="runs/demo/train", samples=16)  # doctest: +SKIP
    """

    name = "gendrive"

    @classmethod
    def validate_options(
        cls,
        checkpoint: str | Path | None = None,
        samples: int = 1,
        noise: str = "step",
        select: str = "pdm",
        evaluator: str | Path | None = None,
        temperature: float = 1.0,
        **_: Any,
    ) -> Path:
        """Check the options that need no model, before any simulation (`gendrive eval` calls this first); the
        scene evaluator is checked by its config against the generator's.

        Returns:
            The checkpoint directory (`resolve_checkpoint`).

        Raises:
            ValueError: no checkpoint, `samples` < 1, a negative `temperature`, an unknown `noise` or `select`,
                `select=learned` without an evaluator or an evaluator for another rule, an evaluator trained for
                another generator config (the message lists the differing fields); `ReadError` (a ValueError): no
                checkpoint or evaluator there.
        """
        if checkpoint is None:
            raise ValueError("the gendrive planner needs a checkpoint (a run directory or a checkpoint directory)")
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        if noise not in NOISE_MODES:
            raise ValueError(f"noise must be one of {', '.join(NOISE_MODES)}, got {noise!r}")
        if not float(temperature) >= 0:
            raise ValueError(f"temperature must be >= 0, got {temperature!r}")
        check_rule(select, evaluator)
        path = resolve_checkpoint(checkpoint)
        if evaluator is not None:
            check_generator(resolve_checkpoint(evaluator), generator_config(path))
        return path

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        samples: int = 1,
        select: str = "pdm",
        seed: int = 0,
        device: str = "auto",
        threads: int | None = None,
        noise: str = "step",
        evaluator: str | Path | None = None,
        temperature: float = 1.0,
    ) -> None:
        self.checkpoint = self.validate_options(
            checkpoint, samples, noise=noise, select=select, evaluator=evaluator, temperature=temperature
        )
        self.config = GenDrivePlannerConfig(
            str(checkpoint),
            int(samples),
            select,
            int(seed),
            device,
            threads,
            noise,
            None if evaluator is None else str(evaluator),
            float(temperature),
        )
        if threads is None and multiprocessing.parent_process() is not None:
            threads = 1  # worker processes run one planner per core: more threads oversubscribe the CPU
        if threads is not None:
            torch.set_num_threads(int(threads))
        self.device = pick_device(device)
        self.model = GenDrive.from_pretrained(self.checkpoint, device=self.device).eval()
        features = self.model.config.features
        horizon = features.future_steps * features.future_interval
        if horizon < MIN_PLAN_HORIZON_S - 1e-9:
            raise ValueError(
                f"{self.checkpoint}: the model plans {horizon} s ahead; the simulator needs {MIN_PLAN_HORIZON_S} s"
            )
        self.featurizer = ObservationFeaturizer(features, self.device)
        self.selector: PlanSelector | None = None
        if samples > 1:
            scorer = resolve_checkpoint(evaluator) if evaluator is not None else None
            self.selector = make_selector(select, evaluator=scorer, device=self.device)
        #: the last planning step's intermediate results
        self.last_plan: GenDrivePlan | None = None

    def initialize(self, scenario: Scenario) -> None:
        self.featurizer.initialize(scenario)
        if self.selector is not None:
            self.selector.initialize(scenario)
        self.last_plan = None

    def generate(self, sample: ObservationSample, scenario_id: str, step: int) -> Generation:
        """Stages 2-4: encode once, sample S joint futures in one batch, roll them out through f."""
        generator = plan_generator(self.config.seed, scenario_id, step if self.config.noise == "step" else None)
        return self.model.generate(
            sample.batch, num_samples=self.config.samples, generator=generator, temperature=self.config.temperature
        )

    def plan(self, planner_input: PlannerInput) -> Trajectory:
        observation, ego, now = planner_input.scenario, planner_input.ego_state, planner_input.time_s
        # 1. the model's input sample at the current step
        sample = self.featurizer.featurize(observation)
        # 2.-4. one encoding, S joint futures, rolled out through the dynamics model
        scenes = self.generate(sample, observation.scenario_id, planner_input.iteration)
        # 6 (before 5, which scores trajectories). the S ego plans as 0.1 s rear-axle trajectories, global frame
        start_speed = float(state_from_history(sample.batch["agents"][:, :1].float())[0, 0, FutureFeature.SPEED])
        dense = scenes.ego_dense[0].float().cpu().numpy()  # (S, T_f x 5, 4)
        plans = ego_plans_to_trajectories(dense, start_speed, sample.frame, now, self.model.config.integration_dt, ego)
        check_plan_start(plans, ego, now)
        # 5. choose one
        if self.selector is None:
            selection = Selection(0, np.full(1, np.nan))
        else:
            selection = self.selector.select(planner_input, plans, GeneratedScenes(sample.batch, scenes.states))
        self.last_plan = self._record(planner_input.iteration, sample, scenes, plans, selection)
        return self.last_plan.trajectory

    @staticmethod
    def _record(
        step: int, sample: ObservationSample, scenes: Generation, plans: Trajectory, selection: Selection
    ) -> GenDrivePlan:
        """The step's results in the global frame."""
        states = scenes.states[0].float().cpu().numpy().astype(np.float64)  # (S, N_a, T_f, 4)
        real = (scenes.agent_valid[0].cpu().numpy() & (sample.agent_index >= 0))[None, :, None]  # (1, N_a, 1)
        xy = to_global(states[..., [FutureFeature.X, FutureFeature.Y]], sample.frame)
        heading = heading_to_global(states[..., FutureFeature.HEADING], sample.frame)
        return GenDrivePlan(
            step=step,
            frame=sample.frame,
            agent_index=sample.agent_index,
            scenes_xy=np.where(real[..., None], xy, np.nan),
            scenes_heading=np.where(real, heading, np.nan),
            plans=plans,
            selection=selection,
        )
