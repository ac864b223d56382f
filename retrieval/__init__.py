"""canonforms.retrieval: pose normalisation, the CM-BOF framework, PSB metrics, data sets (loaders, generator)."""

from .metrics import evaluate, RetrievalScores, pose_confusion, PoseConfusion
from .psb import read_cla, write_cla, read_psb_matrix, write_psb_matrix

__all__: list[str] = []
__all__ += ["evaluate", "RetrievalScores", "pose_confusion", "PoseConfusion", "read_cla", "write_cla", "read_psb_matrix", "write_psb_matrix"]

from .cmbof import CMBOF
__all__ += ["CMBOF"]

from .datasets import Dataset, load_dataset
from .synthetic import generate_model, SYNTHETIC_CLASSES
__all__ += ["Dataset", "load_dataset", "generate_model", "SYNTHETIC_CLASSES"]

from .spatial_pyramid import SpatialPyramid3D
__all__ += ["SpatialPyramid3D"]
