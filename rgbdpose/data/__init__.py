"""Data: the RGB-D Object dataset reader, batching, and the embedded turntable renderer."""

from .collate import collate, letterbox
from .dataset import DatasetError, DatasetWarning, FrameRecord, RGBDObjectDataset, load_symmetry
from .turntable import TurntableSettings, ensure_turntable, write_contact_sheet

__all__ = [
    "RGBDObjectDataset",
    "FrameRecord",
    "DatasetError",
    "DatasetWarning",
    "load_symmetry",
    "collate",
    "letterbox",
    "TurntableSettings",
    "ensure_turntable",
    "write_contact_sheet",
]
