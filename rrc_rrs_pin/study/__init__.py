"""Design studies: workspace and singularity maps, design sweeps, dimension optimisation and robustness.

Of the 2-RRC/1-RRS by its closed form, or of any parameterised mechanism
(a study file whose [mechanism] table names a template, see _template_spec)
by the generic layer, with Pareto sets from NSGA-II. Every evaluation is a
task on dask.distributed (a LocalCluster by default). The command line is
``python -m rrc_rrs_pin.study workspace|sweep|optimize|evaluate|robustness``;
:func:`register` adds a verb to it.
"""

from . import _cli
from ._cli import VERBS, Verb, main, register

try:
    from ._cluster import AutoExecutor, DaskExecutor, SerialExecutor, executor
    from ._evaluate import DesignProblem, DesignResult, pose_margin
    from ._optimize import OptimizeResult, run_optimize
    from ._spec import METRICS, Study, StudyError, load_study
    from ._sweep import SweepResult, design_points, pareto_front, run_sweep
    from ._workspace import CLASSES, PoseMap, WorkspaceResult, classify, largest_centred_box, pose_map, workspace_maps
    from ._pareto import ParetoResult, run_pareto
    from ._robustness import RobustnessResult, run_robustness
    from ._template_design import TemplateProblem
    from ._template_spec import TemplateStudy, load_template_study
    from ._template_workspace import TemplateWorkspace, template_workspace
    from . import _verbs  # noqa: F401  registers the built-in verbs
except ModuleNotFoundError as error:
    # Without the study extra the command still starts, and says in one line what to install.
    if (error.name or "").split(".")[0] not in _cli.STUDY_EXTRA_MODULES:
        raise
    _cli.missing_extra = error.name

__all__ = [
    "AutoExecutor", "CLASSES", "METRICS", "VERBS", "DaskExecutor", "DesignProblem", "DesignResult", "OptimizeResult", "PoseMap",
    "SerialExecutor", "Study", "StudyError", "SweepResult", "Verb", "WorkspaceResult", "classify", "design_points",
    "executor", "largest_centred_box", "load_study", "main", "pareto_front", "pose_map", "pose_margin", "register",
    "run_optimize", "run_sweep", "workspace_maps",
    "ParetoResult", "RobustnessResult", "TemplateProblem", "TemplateStudy", "TemplateWorkspace", "load_template_study",
    "run_pareto", "run_robustness", "template_workspace",
]  # fmt: skip
