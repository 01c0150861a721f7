"""Stateful tracking evaluation (DESIGN §5): Waymo-exact MOTA family, S-MOTA, MOTP_S, IDF1, HOTA."""

from sttrack.metrics.config import EvalConfig
from sttrack.metrics.evaluate import EvalResult, EvalWarning, evaluate, evaluate_folder
from sttrack.metrics.sequence import ClassSequence
from sttrack.metrics.tables import format_tables

__all__ = ["ClassSequence", "EvalConfig", "EvalResult", "EvalWarning", "evaluate",
           "evaluate_folder", "format_tables"]
