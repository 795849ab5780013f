"""Typed schema of ``params.yaml``: one block per stage plus the shared ``world`` block.

Every block forbids unknown keys, so a misspelt key is an error, not a silently ignored setting.
:func:`load_params` turns any validation failure into one :class:`ConfigError` whose message names
each offending key by its dotted path (``expert.horizon: ...``), before any stage does work.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

PositiveInt = Annotated[int, Field(gt=0)]
NonNegInt = Annotated[int, Field(ge=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]

JAMMING_DENSITY = 0.547
"""Share of the plane that random sequential placement of equal discs covers when no disc fits."""


class ConfigError(ValueError):
    """Invalid parameters; the message names every offending key path."""


class Block(BaseModel):
    # allow_inf_nan=False: every float param refuses NaN and infinities ("finite number")
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


def _ordered(lo: float, hi: float, name: str) -> None:
    if not lo < hi:
        raise ValueError(f"{name}: lower bound {lo} must be below upper bound {hi}")


class Range(Block):
    """A closed interval ``[low, high]`` with ``low < high``."""

    low: float
    high: float

    @model_validator(mode="after")
    def _check(self) -> Range:
        _ordered(self.low, self.high, "range")
        return self


# ----------------------------------------------------------------------------------------- world
class WorldParams(Block):
    """Vehicle dynamics and footprint (ORIGINAL_IMPLEMENTATION.md section 2)."""

    dt: PositiveFloat = 0.2
    """Simulation step in seconds."""
    velocity_decay: Annotated[float, Field(gt=0, le=1)] = 0.99
    """Per-step speed factor beta in v' = beta v + a dt."""
    pedal_gain: PositiveFloat = 1.0
    wheelbase: PositiveFloat = 2.0
    pedal_max: PositiveFloat = 1.0
    """Pedal bound: a in [-pedal_max, pedal_max]."""
    steer_max: Annotated[float, Field(gt=0, lt=math.pi / 2)] = 0.8
    """Steering bound in radians: delta in [-steer_max, steer_max]."""
    vehicle_length: PositiveFloat = 2.5
    vehicle_width: PositiveFloat = 1.0


# ---------------------------------------------------------------------------------------- sample
def combination_key(vehicles: int, obstacles: int) -> str:
    """The ``v{N}_o{M}`` name of a combination, as params, file names and metrics keys spell it."""
    return f"v{vehicles}_o{obstacles}"


COMBINATION_KEY = re.compile(r"v([0-9]+)_o([0-9]+)")


def combination_counts(key: str) -> tuple[int, int]:
    """(vehicles, obstacles) of a ``v{N}_o{M}`` key; its sort order (vehicles, then obstacles)."""
    match = COMBINATION_KEY.fullmatch(key)
    if match is None:
        raise ValueError(f"{key!r} is not a combination key v{{vehicles}}_o{{obstacles}}")
    return int(match.group(1)), int(match.group(2))


def combination_grid(value: Any) -> Any:
    """A grid as params spell it, ``{v1_o0: 100, v2_o1: 60, ...}`` (one short params key per
    combination, so ``dvc params diff`` and ``-S sample.train.v1_o0=200`` name single counts), as
    the list of ``{vehicles, obstacles, scenarios}`` the schema holds; a list passes unchanged."""
    if not isinstance(value, dict):
        return value
    grid = []
    for key, scenarios in value.items():
        vehicles, obstacles = combination_counts(str(key))
        if isinstance(scenarios, bool) or not isinstance(scenarios, int) or scenarios < 1:
            raise ValueError(f"{key}: a scenario count must be a positive integer, got {scenarios!r}")
        grid.append({"vehicles": vehicles, "obstacles": obstacles, "scenarios": scenarios})
    return grid


def combination_order(keys) -> list[str]:
    """``v{N}_o{M}`` keys sorted by vehicles, then obstacles."""
    return sorted(keys, key=combination_counts)


def _positive_or_all(n: int) -> int:
    if n == 0 or n < -1:
        raise ValueError(f"n_jobs must be a positive count or -1 (every CPU), got {n}")
    return n


Workers = Annotated[int, AfterValidator(_positive_or_all)]
"""A count of worker processes, or -1 for one per CPU (:func:`worker_count`)."""


def worker_count(n_jobs: int) -> int:
    """The processes a :data:`Workers` value asks for: itself, or every CPU for -1."""
    return (os.cpu_count() or 1) if n_jobs == -1 else n_jobs


class Combination(Block):
    """A (vehicles, obstacles) combination and how many scenarios to draw for it."""

    vehicles: PositiveInt
    obstacles: NonNegInt
    scenarios: PositiveInt

    @property
    def key(self) -> str:
        return combination_key(self.vehicles, self.obstacles)


Grid = Annotated[list[Combination], BeforeValidator(combination_grid)]
"""Scenario counts per combination: ``{v{N}_o{M}: count}`` in params (:func:`combination_grid`)."""


class LayoutParams(Block):
    """Geometry of the scenario samplers (ORIGINAL_IMPLEMENTATION.md section 4)."""

    start_half_width: PositiveFloat = 15.0
    """Collision sampler: starts ~ U([-w, w]^2)."""
    target_reach: PositiveFloat = 20.0
    """Collision sampler: targets lie up to this far past the centre of the starts."""
    target_lateral_sigma: NonNegFloat = 3.0
    scene_shift: NonNegFloat = 10.0
    """The whole scene is shifted by U([-s, s]^2)."""
    normal_half_width: PositiveFloat = 25.0
    """Independent sampler: starts and targets ~ U([-w, w]^2)."""
    min_separation: PositiveFloat = 5.0
    """Minimum pairwise distance between starts and between targets (m)."""
    obstacle_clearance: PositiveFloat = 5.0
    """Minimum gap between an obstacle's edge and every start and target centre (m)."""
    obstacle_radius: Range = Range(low=1.0, high=3.0)
    obstacle_lateral: PositiveFloat = 7.0
    """Obstacles lie up to this far beside the straight start-target route."""
    obstacle_longitudinal_margin: NonNegFloat = 7.0
    """... and from this far before the start to this far past the target."""
    widen_every: PositiveInt = 100
    """Rejection rounds per metre of widening (the original widens by floor(3 f / 100))."""
    widen_step: NonNegFloat = 3.0
    obstacle_widening: Literal["batch", "scenario"] = "batch"
    """How the test obstacles' search window widens. ``batch`` (the original): f counts the
    rounds in which a whole batch of ``widening_batch`` problems did not reduce its number of
    invalid candidates, emulated per scenario with the counter of a fixed reference batch (up to
    6 vehicles); ``scenario``: f counts every round of the scenario itself (wider, earlier)."""
    widening_batch: PositiveInt = 4000
    """Problems in the reference batch of ``batch`` widening (the original's 4000 per row).
    Scenes with more than 6 vehicles (beyond the original's grid) widen per scenario."""
    repair_after: PositiveInt | None = 100
    """Failed whole-layout rounds after which only the vehicles that violate the separation are
    redrawn (so crowded scenes can be drawn); null keeps the original's pure rejection."""

    def vehicle_capacity(self) -> int:
        """The most vehicles the collision-prone sampler can place: starts in the
        ``2w x 2w`` square and targets within ``target_reach`` of the starts' centre, pairwise
        ``min_separation`` apart, at the density at which random sequential placement of discs
        jams (0.547 of the plane; Feder 1980). The windows widen for stragglers, not to hold
        crowds: a count above this would spin in rejection rounds for minutes."""
        d = self.min_separation
        disc = math.pi * d * d / 4
        starts = JAMMING_DENSITY * (2 * self.start_half_width + d) ** 2 / disc
        targets = JAMMING_DENSITY * math.pi * (self.target_reach + d / 2) ** 2 / disc
        return int(min(starts, targets))


class SampleParams(Block):
    """The ``sample`` stage: training and test scenario layouts."""

    seed: NonNegInt = 0
    collision_mode: bool = True
    """Multi-vehicle scenes use the collision-prone sampler (paper default)."""
    train: Grid
    """The training mix (the paper's 11 combinations of section 3.9)."""
    test: Grid
    """The test grid (the paper's 25 combinations, up to 6 vehicles)."""
    layout: LayoutParams = LayoutParams()

    @model_validator(mode="after")
    def _unique_and_feasible(self) -> SampleParams:
        capacity = self.layout.vehicle_capacity()
        for split in ("train", "test"):
            keys = [c.key for c in getattr(self, split)]
            dup = sorted({k for k in keys if keys.count(k) > 1})
            if dup:
                raise ValueError(f"{split}: combination listed twice: {', '.join(dup)}")
            crowded = [c.key for c in getattr(self, split) if self.collision_mode and c.vehicles > capacity]
            if crowded:
                raise ValueError(
                    f"{split}: {', '.join(crowded)}: at most {capacity} vehicles fit the layout "
                    f"(starts within {self.layout.start_half_width:g} m, targets within "
                    f"{self.layout.target_reach:g} m, {self.layout.min_separation:g} m apart); "
                    "raise layout.start_half_width and layout.target_reach or lower the count"
                )
        return self


# ---------------------------------------------------------------------------------------- expert
Solver = Literal["slsqp_fd", "slsqp", "legacy", "ipopt", "best", "policy"]


class CostWeights(Block):
    """MPC cost weights and margins (ORIGINAL_IMPLEMENTATION.md section 3.5, training config)."""

    distance: NonNegFloat = 1.0
    heading: NonNegFloat = 0.5
    obstacle: NonNegFloat = 200.0
    obstacle_margin: PositiveFloat = 3.0
    vehicle: NonNegFloat = 200.0
    vehicle_margin: PositiveFloat = 5.0
    smoothness: NonNegFloat = 0.1


class IpoptParams(Block):
    """IPOPT's own stopping rule (solvers ``ipopt`` and ``best``)."""

    tol: PositiveFloat = 1e-6
    """IPOPT's ``tol``: the scaled KKT error at which it stops."""
    max_iter: PositiveInt = 500
    mu_init: PositiveFloat = 0.1
    """Initial barrier parameter."""


IPOPT_SOLVERS = ("ipopt", "best")
SLSQP_SOLVERS = ("slsqp_fd", "slsqp", "legacy", "best")


class LocalExpertParams(Block):
    """The local expert (``expert.scope: local``, :mod:`multinav.expert.local`)."""

    radius: PositiveFloat | None = None
    """``null``: a vehicle's problem holds the pair terms with every vehicle it can meet within the
    horizon (exact); metres: with the vehicles within this distance now (fewer, inexact)."""
    sweeps: PositiveInt = 2
    """Passes over the vehicles per step (a second frees vehicles that one pass leaves stalled:
    ``bench/expert_scaling.py --rollouts``)."""
    update: Literal["gauss_seidel", "jacobi"] = "gauss_seidel"
    """``gauss_seidel``: each vehicle against the others' latest plans (J never rises);
    ``jacobi``: all against the previous pass's plans."""
    group: PositiveInt = 1
    """After each pass, vehicles whose pair terms are active together (up to this many; a larger
    group is left to its vehicles alone) are solved as one block, which frees a crossing that no
    single vehicle can resolve. 1: vehicles alone only."""


class ExpertParams(Block):
    """The receding-horizon MPC expert."""

    horizon: PositiveInt = 20
    solver: Solver = "slsqp_fd"
    policy: str = "original"
    """Solver ``policy``: the controller whose own controls label the visited states (no MPC):
    ``original`` (the released checkpoint) or a checkpoint file or training folder."""
    scope: Literal["scene", "local"] = "scene"
    """``scene``: one problem over every vehicle's plan (the original). ``local`` (a deviation,
    for crowds): each vehicle's own problem against its neighbours' fixed plans, solved by
    ``slsqp``; see ``local``."""
    local: LocalExpertParams = LocalExpertParams()
    weights: CostWeights = CostWeights()
    smoothness_form: Literal["linear", "squared"] = "linear"
    """``linear``: the original's signed sum of first differences; ``squared``: sum of squares."""
    pair_counting: Literal["ordered", "unordered"] = "ordered"
    """``ordered`` counts each vehicle pair twice, as the original does."""
    tol: PositiveFloat = 1e-5
    """SLSQP's ``ftol`` (solvers ``slsqp_fd``, ``slsqp``, ``legacy`` and ``best``'s SLSQP run)."""
    maxiter: PositiveInt = 100
    """SLSQP's iteration limit (the same solvers)."""
    ipopt: IpoptParams = IpoptParams()
    control_lower: tuple[float, float] | None = None
    """Override of the control box; default is the world's [-pedal_max, -steer_max]."""
    control_upper: tuple[float, float] | None = None

    @model_validator(mode="after")
    def _bounds(self) -> ExpertParams:
        if (self.control_lower is None) != (self.control_upper is None):
            raise ValueError("control_lower and control_upper must be given together")
        if self.control_lower is not None:
            for lo, hi, name in zip(self.control_lower, self.control_upper, ("pedal", "steering")):
                _ordered(lo, hi, f"{name} bounds")
        return self

    @model_validator(mode="after")
    def _local_solver(self) -> ExpertParams:
        if self.scope == "local" and self.solver != "slsqp":
            raise ValueError(f"scope local solves each vehicle's problem with slsqp (the analytic "
                             f"gradient with fixed neighbours); set solver: slsqp, not {self.solver!r}")
        if not self.policy.strip():
            raise ValueError("policy must name a controller: original or a checkpoint path")
        return self


# ----------------------------------------------------------------------------------------- label
class NoiseParams(Block):
    """Gaussian state noise of the expert rollouts (ORIGINAL_IMPLEMENTATION.md section 3.7)."""

    enabled: bool = True
    sigma: tuple[float, float, float, float] = (0.25, 0.25, math.pi / 18, 0.25)
    """Standard deviations for [x, y, psi, v]."""
    noise_free_steps: NonNegInt = 10
    base_offsets: tuple[float, float] = (1.0, 1.001)


class LabelParams(Block):
    """The ``label`` stage: closed-loop expert rollouts over the training scenarios."""

    seed: NonNegInt = 0
    steps: PositiveInt = 120
    """Steps per trajectory (paper 120)."""
    noise: NoiseParams = NoiseParams()
    stop_window: PositiveInt = 10
    stop_tolerance: PositiveFloat = 0.05
    position_tolerance: PositiveFloat = 1.0
    angle_tolerance: PositiveFloat = 0.2
    n_jobs: Workers = -1
    """joblib workers; -1 means every core."""
    backend: Literal["joblib", "dask"] = "joblib"
    scheduler_address: str | None = None
    """Dask scheduler address, required when ``backend`` is ``dask``."""
    trajectories_per_shard: PositiveInt = 64
    keep_every: PositiveInt = 1
    """Keep every k-th visited state of each run as a sample (steps 0, k, 2k, ...); the run itself
    is the same. 1: every state (the original)."""
    max_failure_share: float = Field(0.05, ge=0.0, le=1.0)
    """A shard whose share of failed solves (status failed or error) exceeds this stops the
    stage with an error before the shard is written; complete shards stay."""

    @model_validator(mode="after")
    def _backend(self) -> LabelParams:
        if self.backend == "dask" and not self.scheduler_address:
            raise ValueError("backend 'dask' needs scheduler_address")
        return self


# ----------------------------------------------------------------------------------------- train
class TrainParams(Block):
    """Imitation training of one architecture (ORIGINAL_IMPLEMENTATION.md section 6)."""

    seed: NonNegInt = 0
    max_epochs: PositiveInt = 500
    batch_size: PositiveInt = 4096
    """Samples (problems, not nodes) per optimiser step."""
    lr: PositiveFloat = 0.01
    weight_decay: NonNegFloat = 1e-6
    lr_factor: Annotated[float, Field(gt=0, lt=1)] = 0.2
    lr_patience: NonNegInt = 15
    """Epochs without validation improvement before the learning rate drops (paper 15, code 10)."""
    min_lr: NonNegFloat = 1e-8
    early_stop: PositiveInt = 50
    """Epochs without validation improvement before training stops (paper 50, code 15)."""
    obstacle_weight: NonNegFloat = 0.1
    """Weight of the squared obstacle-node outputs in the loss."""
    val_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.2
    """Share of *trajectories* held out for validation (4:1 split)."""
    split: Literal["trajectory", "step"] = "trajectory"
    """``step`` reproduces the original's leaky split of single time steps."""
    proximity_weight: NonNegFloat = 0.0
    """Deviation, off by default: a vehicle's error counts (1 + this) times in the training loss
    while another vehicle is within ``proximity_radius`` (the validation loss stays unweighted)."""
    proximity_radius: PositiveFloat = 10.0
    """Distance in m (vehicle centres) below which ``proximity_weight`` applies."""
    data_fraction: Annotated[float, Field(gt=0, le=1)] = 1.0
    """Share f of the training split's trajectories kept, drawn per (vehicles, obstacles)
    combination; the validation split is unchanged. Below 1 only for learning curves: training
    then runs the same number of optimiser steps as on all the data
    (:func:`multinav.training.run.schedule_at_share`)."""
    augment: bool = False
    """Deviation, off by default (the original has it, switched off): every training minibatch is
    moved rigidly, scene by scene, by a random rotation and shift (the validation set is not)."""
    teacher: Literal["expert", "original"] = "expert"
    """Whose controls are the targets: the MPC expert's labels (the paper), or ``original``, the
    released checkpoint's controls on the same states (the distillation test: a deviation that
    separates the training recipe from the labels)."""
    snapshot_every: NonNegInt = 0
    """Keep the weights of every k-th epoch as ``snapshots/epoch_{e}.pt`` beside best.pt (the
    ``curve`` stage evaluates them in closed loop: success against the optimiser's budget). 0: none.
    It changes no weight, so a training resumes across a change of it."""
    init: str | None = None
    """Fine-tuning (the original's ``pretrained model``): start from these weights instead of a
    fresh initialisation: ``original`` (the released checkpoint, for the paper's A-GNN) or a
    checkpoint file or training folder of the same architecture and model settings. ``null``:
    from scratch."""
    device: Literal["auto", "cpu", "cuda"] = "auto"


# ----------------------------------------------------------------------------------------- model
class ModelParams(Block):
    """Graph controller architectures (ORIGINAL_IMPLEMENTATION.md section 5).

    ``original`` (the released checkpoint) ignores these and keeps the checkpoint's own shape.
    """

    hidden: PositiveInt = 80
    """Node width d of the backbone; each residual block widens to 2 d inside."""
    blocks: PositiveInt = 2
    """Residual blocks of two graph layers each (paper: 2, i.e. L = 4 graph layers)."""
    latent: Annotated[int, Field(ge=2)] | None = None
    """U-Attention latent width K; ``null`` means K = the layer's output width (the released
    checkpoint); the original code asked for 512 and silently got the output width."""
    norm: Literal["batch", "layer", "none"] = "batch"
    """Normalisation everywhere (``batch`` is faithful; ``layer``/``none`` avoid BatchNorm over
    edges and on the 2-dim output)."""
    radius: PositiveFloat | None = None
    """Distance gate in metres: keep an edge j -> i only if ||p_j - p_i|| - r_j <= radius.
    ``null`` is the paper's dense graph. The model carries it (and its checkpoint), so training,
    evaluation, runtime and the figures all build its graphs with the same gate."""
    edge_geometry: bool = False
    """A deviation, for the U-Attention models and TransformerConv only (so set it under
    ``architectures``): every edge input also gets the pair's geometry in the receiving vehicle's
    frame (offset, gap to the edge, relative velocity; :func:`multinav.models.graph.edge_geometry`).
    The paper's edges see raw global coordinates only."""


TRAINABLE_ARCHITECTURES = (
    "agnn",
    "gain",
    "transformer",
    "edgeconv",
    "mlp",
    "agnn_no_concat",
    "agnn_no_unet",
)
"""Every architecture the ``train`` stage trains (the models registry holds their builders)."""
ArchName = Literal[TRAINABLE_ARCHITECTURES]


class ModelOverrides(Block):
    """Settings of one architecture that differ from the shared ``model`` block."""

    hidden: PositiveInt | None = None
    blocks: PositiveInt | None = None
    latent: Annotated[int, Field(ge=2)] | None = None
    norm: Literal["batch", "layer", "none"] | None = None
    radius: PositiveFloat | None = None
    edge_geometry: bool | None = None


EDGE_GEOMETRY_ARCHITECTURES = ("agnn", "agnn_no_concat", "agnn_no_unet", "transformer")
"""The architectures whose graph layer takes edge attributes: U-Attention and TransformerConv."""


# ------------------------------------------------------------------------------------------ mine
CombinationKey = Annotated[str, Field(pattern=r"^v[1-9][0-9]*_o[0-9]+$")]


class MineExpertParams(Block):
    """Overrides of ``expert`` for the mined labels only (crowds: ``solver: slsqp``, ``scope: local``)."""

    solver: Solver | None = None
    scope: Literal["scene", "local"] | None = None
    local: LocalExpertParams | None = None


class MineParams(Block):
    """The ``mine@{arch}`` stage: collision mining, rounds of DAgger restricted to contacts (a
    deviation, off by default; :mod:`multinav.training.mining`)."""

    enabled: bool = False
    """``train@{arch}`` also trains on the samples ``mine@{arch}`` found, for the architectures below."""
    architectures: list[ArchName] = ["agnn"]
    """Which architectures mine (``mine@{arch}`` of the others writes nothing)."""
    samples_from: dict[ArchName, ArchName] = {arch: arch for arch in TRAINABLE_ARCHITECTURES}
    """Whose mined samples ``train@{arch}`` adds, per architecture: its own by default; every
    entry ``agnn`` trains all of them on the A-GNN's rounds (one data set for every model, as the
    paper compares them). dvc.yaml's train stages come from this map, so it names every one."""
    rounds: PositiveInt = 1
    """Round r mines with the model trained on the labels and rounds 1..r-1."""
    scenarios_per_combination: PositiveInt = 300
    """Fresh scenarios per training combination and round (split ``mine``, the training placement)."""
    steps_before_contact: NonNegInt = 10
    """A new start is the scene this many steps before an episode's first contact."""
    expert_steps: PositiveInt = 40
    """The expert's noise-free run from each new start."""
    combinations: list[CombinationKey] | None = None
    """Which combinations to mine (``v{N}_o{M}``, any counts); default: the training ones."""
    arena: Literal["fixed", "growing"] | None = None
    """``null``: the training layout; ``fixed`` or ``growing``: that scale arena's geometry at each
    count (``scale.fixed``, ``scale.growing``), with its step budget, still the training placement."""
    expert: MineExpertParams = MineExpertParams()
    """Overrides of ``expert`` for the mined labels."""
    n_jobs: Workers = -1
    """Expert worker processes (-1: every CPU)."""

    @model_validator(mode="after")
    def _every_architecture_has_a_source(self) -> MineParams:
        missing = [arch for arch in TRAINABLE_ARCHITECTURES if arch not in self.samples_from]
        if missing:
            raise ValueError(f"samples_from must name every architecture (dvc.yaml's train stages); missing {missing}")
        return self


# -------------------------------------------------------------------------------------- evaluate
class EvaluateParams(Block):
    """The ``evaluate`` stage: closed-loop rollouts on the test scenarios and their metrics."""

    max_steps: PositiveInt = 200
    stop_window: Annotated[int, Field(ge=2)] = 10
    """An episode ends once every vehicle was still over this many states."""
    stop_tolerance: PositiveFloat = 0.05
    """Still: path length below this and summed heading change below twice this over the window."""
    position_tolerance: PositiveFloat = 1.25
    angle_tolerance: PositiveFloat = 0.2
    batch_size: PositiveInt = 2048
    """Scenes stepped together (one policy call per step for all of them)."""
    combinations: list[CombinationKey] | None = None
    """Which test combinations (``v{N}_o{M}``) to evaluate; default: every one in the test file."""
    scenarios_per_combination: PositiveInt | None = None
    """Take the first K scenarios of each combination; default: all of them."""
    step_efficiency: bool = True
    """Also run each policy with vehicle-vehicle edges removed (doubles the cost)."""
    chunk_scenes: PositiveInt | None = 32
    """Each policy call is split into runs of this many scenes (same controls, faster: the forward's
    per-edge tensors stay in cache); ``None``: one call for the whole batch."""
    n_jobs: Workers = 1
    """Worker processes running batches in parallel (joblib; -1: one per CPU). Same results, same order."""


# --------------------------------------------------------------------------------------- runtime
class RuntimeParams(Block):
    """The ``runtime`` stage: per-step wall time of the expert and of every model, batch 1."""

    scenarios_per_combination: PositiveInt = 3
    """Test scenarios per combination (the first ones of data/scenarios/test.parquet)."""
    steps: Annotated[int, Field(ge=2)] = 30
    """Controller calls per scenario, in closed loop."""
    warmup: NonNegInt = 5
    """Calls per scenario not counted (caches, allocator, first graph)."""
    expert_max_vehicles: NonNegInt = 3
    """The MPC expert is timed only up to this many vehicles (the paper stops at 3)."""
    threads: PositiveInt = 1
    """torch intra-op threads while timing."""

    @model_validator(mode="after")
    def _warmup(self) -> RuntimeParams:
        if self.warmup >= self.steps:
            raise ValueError(f"warmup ({self.warmup}) must be below steps ({self.steps})")
        return self


# ---------------------------------------------------------------------------------------- report
class ReportParams(Block):
    """The ``report`` stage: which episodes the figures show."""

    figure_combination: CombinationKey = "v6_o2"
    """Every model's trajectories and the GIF show this combination's scenario..."""
    figure_index: NonNegInt = 0
    """... number ``figure_index`` (in test-table order)."""
    attention_combination: CombinationKey = "v3_o2"
    attention_index: NonNegInt = 0
    gif_every: PositiveInt = 2
    """Frame stride of the GIF (1 = every simulation step)."""


# ----------------------------------------------------------------------------------------- scale
CONTROLLER_NAMES = (*TRAINABLE_ARCHITECTURES, "original", "pursuit")
"""Every controller a closed-loop stage runs: the trained ones, the released checkpoint, pursuit."""
ControllerName = Literal[CONTROLLER_NAMES]


class ArenaParams(Block):
    """One arena of the scale grid: the collision-prone placement (starts ``min_separation``
    apart, each target past the starts' centre) with starts in a square of half-width
    ``start_half_width``, targets up to ``target_reach`` past the centre, no scene shift."""

    start_half_width: PositiveFloat
    target_reach: PositiveFloat
    grows_from: PositiveInt | None = None
    """``null``: the same arena at every count. N0: both lengths grow by √(N / N0), which keeps the
    density that N0 vehicles have at the lengths above."""
    combinations: list[CombinationKey]

    def growth(self, vehicles: int) -> float:
        """The factor on both lengths at ``vehicles`` vehicles."""
        return math.sqrt(vehicles / self.grows_from) if self.grows_from else 1.0

    def half_width(self, vehicles: int) -> float:
        """The start square's half-width at ``vehicles`` vehicles."""
        return self.start_half_width * self.growth(vehicles)

    def layout(self, base: LayoutParams, vehicles: int) -> LayoutParams:
        """``base`` (the ``sample.layout`` geometry) in this arena at ``vehicles`` vehicles."""
        reach = self.target_reach * self.growth(vehicles)
        return base.model_copy(update={"start_half_width": self.half_width(vehicles), "target_reach": reach,
                                       "scene_shift": 0.0})  # fmt: skip

    def max_steps(self, vehicles: int) -> int:
        """The step budget of an episode here (:func:`arena_max_steps`)."""
        return arena_max_steps(self.half_width(vehicles))


def arena_max_steps(start_half_width: float) -> int:
    """The step budget of an episode in an arena whose start square has side L = 2 w:
    100 · ⌈1 + L / 30 m⌉. It gives the paper's 200 steps at its 30 m square, 300 at 50 m and 400
    in the 87 m square of 50 vehicles at the test density."""
    return 100 * math.ceil(1 + 2 * start_half_width / 30.0)


class SafetyFilterParams(Block):
    """A run-time safety filter around the learned policy (:mod:`multinav.evaluation.safety`): a
    deviation beyond the paper; the policy alone is always evaluated too."""

    enabled: bool = False
    """Also evaluate every controller with the filter (``reports/metrics/scale/{arch}_filtered.json``)."""
    horizon: PositiveInt = 5
    """Steps each vehicle's held control is looked ahead."""
    margin: NonNegFloat = 0.0
    """Predicted clearance (m, between circles around the footprints) below which a control is replaced."""
    passes: PositiveInt = 5
    """Rounds of checks, each against the others' controls of the round before (fewer if none changes)."""
    max_speed: PositiveFloat | None = None
    """A speed cap (m/s): each pedal is clipped so that the next speed stays within it (None: none)."""
    goal_horizon: PositiveFloat | None = None
    """The policy behind the filter sees each target at most this far ahead (m), on the straight
    line to it (None: the targets as they are)."""


class ScaleParams(Block):
    """The ``sample_scale`` and ``scale@{arch}`` stages: beyond the paper, 8 to 50 vehicles."""

    controllers: list[ControllerName] = ["agnn", "original"]
    """Which ``scale@{arch}`` stages evaluate (the others write an empty file)."""
    scenarios_per_combination: PositiveInt = 200
    fixed: ArenaParams = ArenaParams(
        start_half_width=25.0, target_reach=20.0, combinations=["v8_o0", "v10_o0", "v12_o0", "v15_o0", "v20_o0"]
    )
    """A 50 m x 50 m start square at every count (the authors' follow-up work)."""
    growing: ArenaParams = ArenaParams(
        start_half_width=15.0, target_reach=20.0, grows_from=6, combinations=["v10_o0", "v20_o0", "v50_o0", "v50_o25"]
    )
    """The density of the 6-vehicle test layouts at every count."""
    radius: PositiveFloat | None = None
    """A distance gate (m) for every model's graph on the grid (None: each model's own ``model.radius``;
    the released checkpoint's is dense)."""
    safety_filter: SafetyFilterParams = SafetyFilterParams()
    """Each controller again with a run-time safety filter (off: the learned policy alone)."""

    def arenas(self) -> dict[str, ArenaParams]:
        return {"fixed": self.fixed, "growing": self.growing}

    def scenario_count(self) -> int:
        """Scenarios (and so episodes per controller) in the whole grid."""
        return self.scenarios_per_combination * sum(len(a.combinations) for a in self.arenas().values())


# ------------------------------------------------------------------------------------------ root
class Params(Block):
    """The whole of ``params.yaml``."""

    profile: str = "default"
    """The scale profile last applied by ``multinav profile`` (documentation only)."""
    world: WorldParams = WorldParams()
    sample: SampleParams
    expert: ExpertParams = ExpertParams()
    label: LabelParams = LabelParams()
    train: TrainParams = TrainParams()
    model: ModelParams = ModelParams()
    architectures: dict[ArchName, ModelOverrides] = {}
    """Per-architecture overrides of ``model``; ``train@{arch}`` depends only on its own entry."""
    mine: MineParams = MineParams()
    evaluate: EvaluateParams = EvaluateParams()
    runtime: RuntimeParams = RuntimeParams()
    report: ReportParams = ReportParams()
    scale: ScaleParams = ScaleParams()

    def mine_expert(self) -> ExpertParams:
        """The expert of the mined labels: ``expert`` with ``mine.expert``'s overrides."""
        overrides = self.mine.expert.model_dump(exclude_none=True)
        return ExpertParams.model_validate({**self.expert.model_dump(), **overrides})

    def mine_arena(self) -> ArenaParams | None:
        """The scale arena of ``mine.arena`` (``scale.fixed`` or ``scale.growing``), or None."""
        return None if self.mine.arena is None else getattr(self.scale, self.mine.arena)

    def mine_layout(self, vehicles: int) -> LayoutParams:
        """The layout of mined scenes of ``vehicles`` vehicles: the training one, or the arena's."""
        arena = self.mine_arena()
        return self.sample.layout if arena is None else arena.layout(self.sample.layout, vehicles)

    def model_for(self, arch: str) -> ModelParams:
        """The model settings of ``arch``: the shared block with its overrides applied."""
        overrides = self.architectures.get(arch)  # type: ignore[call-overload]
        if overrides is None:
            return self.model
        return self.model.model_copy(update=overrides.model_dump(exclude_unset=True))

    @model_validator(mode="after")
    def _blocks_agree(self) -> Params:
        """The checks across blocks, each problem of each reported at once."""
        problems = [problem for check in (self._references_resolve, self._scale_grid_fits, self._mining_resolves,
                                          self._edge_geometry_only_where_supported) for problem in check()]  # fmt: skip
        if problems:
            raise ValueError("\n".join(problems))
        return self

    def _references_resolve(self) -> list[str]:
        """Combination keys name test combinations that exist, figure episodes exist."""
        test = {c.key: c.scenarios for c in self.sample.test}
        missing = [k for k in self.evaluate.combinations or [] if k not in test]
        problems = []
        if missing:
            problems.append(f"evaluate.combinations: {', '.join(missing)} not in sample.test ({', '.join(test)})")
        evaluated = self.evaluate.combinations or list(test)
        for figure in ("figure", "attention"):
            key = getattr(self.report, f"{figure}_combination")
            index = getattr(self.report, f"{figure}_index")
            if key not in evaluated:
                problems.append(f"report.{figure}_combination: {key} is not evaluated ({', '.join(evaluated)})")
            elif key in test:  # an evaluated key outside sample.test is named above
                count = min(test[key], self.evaluate.scenarios_per_combination or test[key])
                if index >= count:
                    problems.append(f"report.{figure}_index: {index}, but {key} has {count} evaluated scenarios")
        return problems

    def _scale_grid_fits(self) -> list[str]:
        problems = []
        for name, arena in self.scale.arenas().items():
            for key in arena.combinations:
                vehicles = combination_counts(key)[0]
                capacity = arena.layout(self.sample.layout, vehicles).vehicle_capacity()
                if vehicles > capacity:
                    problems.append(f"scale.{name}.combinations: {key}: at most {capacity} vehicles fit this arena")
        return problems

    def _mining_resolves(self) -> list[str]:
        try:
            self.mine_expert()
        except ValidationError as err:
            return [f"mine.expert: {err.errors()[0]['msg'].removeprefix('Value error, ')}"]
        problems = []
        for key in self.mine.combinations or []:
            vehicles = combination_counts(key)[0]
            capacity = self.mine_layout(vehicles).vehicle_capacity()
            if vehicles > capacity:
                where = f"the {self.mine.arena} arena" if self.mine.arena else "the training layout"
                problems.append(f"mine.combinations: {key}: at most {capacity} vehicles fit {where}")
        return problems

    def _edge_geometry_only_where_supported(self) -> list[str]:
        wrong = [a for a in TRAINABLE_ARCHITECTURES
                 if a not in EDGE_GEOMETRY_ARCHITECTURES and self.model_for(a).edge_geometry]  # fmt: skip
        if not wrong:
            return []
        where = "model.edge_geometry" if self.model.edge_geometry else f"architectures.{wrong[0]}.edge_geometry"
        return [f"{where}: edge geometry is for {', '.join(EDGE_GEOMETRY_ARCHITECTURES)} only, "
                f"not {', '.join(wrong)}; set it under architectures.agnn"]  # fmt: skip


def _format(err: ValidationError, source: str) -> str:
    lines = [f"{source}: invalid parameters"]
    for e in err.errors():
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key (misspelt?)"
        if e["loc"]:
            lines.append(f"  {'.'.join(str(p) for p in e['loc'])}: {msg}")
        else:  # the checks across blocks: each problem names its own keys
            lines.extend(f"  {problem}" for problem in msg.split("\n"))
    return "\n".join(lines)


def parse_params(raw: dict[str, Any], source: str = "params") -> Params:
    """Validate a parsed ``params.yaml`` mapping; raises :class:`ConfigError`."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a mapping of blocks, got {type(raw).__name__}")
    try:
        # JSON mode: YAML lists may fill tuple fields, while strict typing still rejects
        # "20" for an int or 1 for a bool.
        return Params.model_validate_json(json.dumps(raw))
    except ValidationError as err:
        raise ConfigError(_format(err, source)) from None


OVERRIDE_MAPS = ("architectures",)
"""Blocks of per-entry overrides, in which an unstated key means "inherit", not "the default"."""


def unstated_keys(raw: dict[str, Any], params: Params) -> dict[str, Any]:
    """The keys of ``params`` that ``raw`` leaves to their defaults (dotted paths; inside
    :data:`OVERRIDE_MAPS` only the entries themselves count), with those defaults."""

    def walk(full: dict, given: Any, path: str) -> dict[str, Any]:
        missing = {}
        for key, value in full.items():
            dotted = f"{path}.{key}" if path else key
            if not isinstance(given, dict) or key not in given:
                missing[dotted] = value
            elif isinstance(value, dict) and path not in OVERRIDE_MAPS:
                missing |= walk(value, given[key], dotted)
        return missing

    return walk(params.model_dump(mode="json"), raw, "")


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last one
    silently: a grid listing ``v1_o0`` twice would lose a count)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice in one mapping", key_node.start_mark)  # fmt: skip
            seen.add(key)
        return super().construct_mapping(node, deep)


def load_params(path: str | Path = "params.yaml", complete: bool = False) -> Params:
    """Read and validate ``params.yaml``. With ``complete`` (the pipeline's own reads) every key
    must be written out: DVC tracks the values the file states, so a key left to its default
    would not rerun a stage when the default changed."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such parameter file")
    with path.open() as f:
        try:
            raw = yaml.load(f, Loader=_UniqueKeyLoader)
        except yaml.constructor.ConstructorError as err:
            raise ConfigError(f"{path}: line {err.problem_mark.line + 1}: {err.problem}") from None
    params = parse_params(raw, str(path))
    missing = unstated_keys(raw, params) if complete else {}
    if missing:
        lines = [f"{path}: keys not written out (DVC sees only stated values; write each with its value)"]
        lines += [f"  {key}: not stated (default {json.dumps(value)})" for key, value in missing.items()]
        raise ConfigError("\n".join(lines))
    return params


BLOCKS = tuple(Params.model_fields)

STAGE_PARAMS: dict[str, tuple[str, ...]] = {
    "validate": BLOCKS,
    "sample": ("sample",),
    "label": ("world", "expert", "label"),
    "mine": ("mine", "sample.seed", "sample.collision_mode", "sample.layout", "sample.train", "world", "expert",
             "label", "train", "model", "architectures.{arch}", "evaluate.max_steps", "evaluate.stop_window",
             "evaluate.stop_tolerance", "evaluate.batch_size", "evaluate.chunk_scenes", "scale.fixed",
             "scale.growing"),
    "train": ("train", "model", "architectures.{arch}", "world.pedal_max", "world.steer_max", "mine.enabled",
              "mine.architectures", "mine.samples_from.{arch}"),
    "evaluate": ("evaluate", "world"),
    "curve": ("evaluate", "world"),
    "study": ("sample.train", "label.keep_every", "train"),
    "headline": (),
    "runtime": ("runtime", "expert", "world"),
    "sample_scale": ("sample.seed", "sample.layout", "scale"),
    "scale": ("scale", "evaluate", "world"),
    "report": ("report", "train", "model", "architectures", "world", "sample.train", "label.steps",
               "expert.horizon", "expert.solver", "evaluate.max_steps"),
}  # fmt: skip
"""The dotted params keys each stage reads: what dvc.yaml declares for it (a test compares the
two), and all :func:`load_stage_params` lets it read."""


class UndeclaredParamsError(AttributeError):
    """A stage read a params key that dvc.yaml does not declare for it (a change would not rerun it)."""


def _covered(key: str, declared: tuple[str, ...]) -> bool:
    return any(key == d or key.startswith(d + ".") for d in declared)


class StageParams:
    """A read-only view of :class:`Params` through which a stage reads only its declared keys
    (:data:`STAGE_PARAMS`): reading any other raises :class:`UndeclaredParamsError`, so a stage
    cannot depend on a key whose change DVC would not see. A method of a block (``bicycle()``,
    ``model_dump()``) counts as reading the whole block."""

    def __init__(self, value: Block, stage: str, declared: tuple[str, ...], path: str = ""):
        self._value, self._stage, self._declared, self._path = value, stage, declared, path

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        value = getattr(self._value, name)
        key = f"{self._path}.{name}" if self._path else name
        if _covered(key, self._declared):
            return value
        if isinstance(value, BaseModel | dict) and any(d.startswith(key + ".") for d in self._declared):
            return StageParams(value, self._stage, self._declared, key)
        raise UndeclaredParamsError(
            f"stage {self._stage} reads params key {key}, which it does not declare "
            f"(multinav.config.STAGE_PARAMS and dvc.yaml: {', '.join(self._declared)})"
        )

    def __getitem__(self, name: str):
        """An entry of a dict-valued key (``mine.samples_from.gain``), under the same rule."""
        if not isinstance(self._value, dict):
            raise TypeError(f"params key {self._path} is not a mapping")
        key = f"{self._path}.{name}"
        if not _covered(key, self._declared):
            raise UndeclaredParamsError(f"stage {self._stage} reads params key {key}, which it does not declare")
        return self._value[name]

    # Params' own helpers, reading through the view (so the keys they read must be declared)
    mine_expert = Params.mine_expert
    mine_arena = Params.mine_arena
    mine_layout = Params.mine_layout

    def model_for(self, arch: str) -> ModelParams:
        for key in ("model", f"architectures.{arch}"):
            if not _covered(key, self._declared):
                raise UndeclaredParamsError(f"stage {self._stage} reads params key {key}, which it does not declare")
        return self._value.model_for(arch)

    def model_copy(self, *, update: dict[str, Any]) -> StageParams:
        """The view of a copy with the declared blocks in ``update`` replaced."""
        for key in update:
            if not _covered(f"{self._path}.{key}" if self._path else key, self._declared):
                raise UndeclaredParamsError(f"stage {self._stage} replaces params key {key}, which it does not declare")
        return StageParams(self._value.model_copy(update=update), self._stage, self._declared, self._path)


def load_stage_params(path: str | Path, stage: str, **names: str) -> Params:
    """:func:`load_params` for a stage entry point, seen through :class:`StageParams` (``names``
    fill the templates of :data:`STAGE_PARAMS`, e.g. ``arch``): on bad params, one line on stderr
    naming the stage and every problem, and exit code 2, before the stage touches anything. The
    process then computes on ``OMP_NUM_THREADS`` threads, 1 unless set (:mod:`multinav.threads`)."""
    from multinav.threads import hold_threads

    try:
        hold_threads()
        params = load_params(path, complete=True)
    except (ConfigError, ValueError) as err:
        print(f"{stage}: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    declared = tuple(key.format(**names) for key in STAGE_PARAMS[stage])
    return StageParams(params, stage, declared)  # type: ignore[return-value]
