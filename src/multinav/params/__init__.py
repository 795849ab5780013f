"""Typed schema of ``params.yaml``: one module per block, the root that checks them together,
loading, and the stage contract.

===========================  =================================================================
module                       holds
===========================  =================================================================
:mod:`~.base`                the strict :class:`Block` base, bounded types, :class:`ConfigError`
:mod:`~.world` ...           one block each: ``world``, ``sample``, ``expert``, ``label``,
:mod:`~.scale`               ``train``, ``model``, ``mine``, ``evaluate``, ``runtime``, ``report``,
                             ``scale``
:mod:`~.root`                :class:`Params`, the whole file, and the checks across blocks
:mod:`~.loading`             :func:`load_params`: strict YAML, validation, one error naming every key
:mod:`~.stages`              :data:`STAGE_PARAMS`, the keys each stage reads (dvc.yaml declares the
                             same), and :func:`load_stage_params`, the view that reads no other
===========================  =================================================================

Every block forbids unknown keys, so a misspelt key is an error, not a silently ignored setting.
:func:`load_params` turns any validation failure into one :class:`ConfigError` whose message names
each offending key by its dotted path (``expert.horizon: ...``), before any stage does work. The
domain rules the schema checks against live in the domain: combination keys in
:mod:`multinav.world.combinations`, arena capacity and step budgets in :mod:`multinav.world.arena`.
"""

from multinav.params.base import Block, ConfigError, Range
from multinav.params.evaluate import EvaluateParams
from multinav.params.expert import (
    IPOPT_SOLVERS,
    SLSQP_SOLVERS,
    CostWeights,
    ExpertParams,
    IpoptParams,
    LocalExpertParams,
)
from multinav.params.label import LabelParams, NoiseParams
from multinav.params.loading import load_params, parse_params, unstated_keys
from multinav.params.mine import MineParams
from multinav.params.model import EDGE_GEOMETRY_ARCHITECTURES, TRAINABLE_ARCHITECTURES, ModelOverrides, ModelParams
from multinav.params.report import ReportParams
from multinav.params.root import Params
from multinav.params.runtime import RuntimeParams
from multinav.params.sample import Combination, LayoutParams, SampleParams, combination_grid
from multinav.params.scale import CONTROLLER_NAMES, ArenaParams, SafetyFilterParams, ScaleParams
from multinav.params.stages import BLOCKS, STAGE_PARAMS, StageParams, UndeclaredParamsError, load_stage_params
from multinav.params.train import TrainParams
from multinav.params.world import WorldParams

__all__ = [
    "BLOCKS", "CONTROLLER_NAMES", "EDGE_GEOMETRY_ARCHITECTURES", "IPOPT_SOLVERS", "SLSQP_SOLVERS", "STAGE_PARAMS",
    "TRAINABLE_ARCHITECTURES", "ArenaParams", "Block", "Combination", "ConfigError", "CostWeights", "EvaluateParams",
    "ExpertParams", "IpoptParams", "LabelParams", "LayoutParams", "LocalExpertParams", "MineParams", "ModelOverrides",
    "ModelParams", "NoiseParams", "Params", "Range", "ReportParams", "RuntimeParams", "SafetyFilterParams",
    "SampleParams", "ScaleParams", "StageParams", "TrainParams", "UndeclaredParamsError", "WorldParams",
    "combination_grid", "load_params", "load_stage_params", "parse_params", "unstated_keys",
]  # fmt: skip
