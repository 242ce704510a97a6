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

#: The turntable names and the modules that define them.
_TURNTABLE = {"TurntableSettings": "turntable_settings", "ensure_turntable": "turntable",
              "write_contact_sheet": "contact_sheet"}


def __getattr__(name: str):
    # Lazy, so that `python -m rgbdpose.data.turntable` does not import the module twice.
    if name in _TURNTABLE:
        from importlib import import_module

        return getattr(import_module(f".{_TURNTABLE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
