"""The whole of ``params.yaml``: every block, and the checks across blocks.
"""

from __future__ import annotations

from pydantic import ValidationError, model_validator

from multinav.params.base import Block
from multinav.params.evaluate import EvaluateParams
from multinav.params.expert import ExpertParams
from multinav.params.label import LabelParams
from multinav.params.mine import MineParams
from multinav.params.model import (
    EDGE_GEOMETRY_ARCHITECTURES,
    TRAINABLE_ARCHITECTURES,
    ArchName,
    ModelOverrides,
    ModelParams,
)
from multinav.params.report import ReportParams
from multinav.params.runtime import RuntimeParams
from multinav.params.sample import LayoutParams, SampleParams
from multinav.params.scale import ArenaParams, ScaleParams
from multinav.params.train import TrainParams
from multinav.params.world import WorldParams
from multinav.world.combinations import combination_counts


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
        checks = (self._references_resolve, self._counts_fit, self._scale_grid_fits, self._mining_resolves,
                  self._edge_geometry_only_where_supported)  # fmt: skip
        problems = [problem for check in checks for problem in check()]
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

    def _counts_fit(self) -> list[str]:
        """The stages that take the first K test scenarios of each combination they run find K."""
        test = {c.key: c.scenarios for c in self.sample.test}
        evaluated = [k for k in self.evaluate.combinations or test if k in test]
        problems = []
        for block, keys in ((self.evaluate, evaluated), (self.runtime, list(test))):
            k = block.scenarios_per_combination
            short = [f"{key} ({test[key]})" for key in keys if k is not None and test[key] < k]
            if short:
                name = "evaluate" if block is self.evaluate else "runtime"
                problems.append(f"{name}.scenarios_per_combination: {k}, more than sample.test holds of "
                                f"{', '.join(short)}")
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
