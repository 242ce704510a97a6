"""Data: the RGB-D Object dataset reader, batching, and the embedded turntable renderer."""

from .collate import collate, letterbox
from .dataset import DatasetError, DatasetWarning, FrameRecord, RGBDObjectDataset, load_symmetry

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

_TURNTABLE = ("TurntableSettings", "ensure_turntable", "write_contact_sheet")


def __getattr__(name):
    # Lazy, so that `python -m rgbdpose.data.turntable` does not import the module twice.
    if name in _TURNTABLE:
        from . import turntable

        return getattr(turntable, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
