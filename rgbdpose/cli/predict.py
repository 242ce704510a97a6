"""``predict.py`` / ``rgbdpose-predict``: the yaw of new frames from a trained run, per method, as CSV or JSON.

    python predict.py --run RUN [--category NAME] INPUT... [--out FILE.csv|FILE.json] [--methods MKL-F,gsGB]

Each INPUT is a frame (its stem ``<dir>/<instance>_<video>_<frame>`` or one of its ``*_crop.png``,
``*_depthcrop.png``, ``*_maskcrop.png`` files) or a folder, searched for ``*_crop.png`` frames
(a folder in the dataset's layout, ``<category>/<instance>/``, or any folder of crops). The
category model is ``--category``, or else read from each frame's name
(``<category>_<k>_<video>_<frame>``). Without ``--out`` the table goes to standard output as CSV.
A bad input (missing or undecodable file, unknown category) stops with one line naming it.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

from .errors import run_command

__all__ = ["predict_main", "find_frames"]


def find_frames(inputs: list[str]) -> list[str]:
    """The frame stems named by ``inputs`` (files, stems or folders), sorted within each folder."""
    from rgbdpose.data.layout import DatasetError
    from rgbdpose.inference import crop_stem

    stems: list[str] = []
    for raw in inputs:
        p = Path(raw)
        if p.is_dir():
            found = sorted(crop_stem(f) for f in p.rglob("*_crop.png"))
            if not found:
                raise DatasetError(f"{p}: no *_crop.png frame in or below this folder")
            stems += found
        elif p.is_file() or Path(crop_stem(raw) + "_crop.png").is_file():
            stems.append(crop_stem(raw))
        else:
            raise DatasetError(f"{raw}: no such file, folder or frame stem")
    return list(dict.fromkeys(stems))


def _category_of(stem: str, given: str | None) -> str:
    from rgbdpose.data.layout import STEM, DatasetError

    if given:
        return given
    m = STEM.match(Path(stem).name)
    if m is None:
        raise DatasetError(f"{stem}: cannot read the category from the name (expected <category>_<k>_<video>_<frame>); "
                           "give --category")
    return m.group("category")


def predict_main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="predict.py", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="a finished train.py run folder (config.yaml and models/)")
    ap.add_argument("--category", default=None, help="the model to use (default: each frame's category from its name)")
    ap.add_argument("--methods", default=None,
                    help="comma-separated methods, as result keys (MKL-F) or as the config spells them (mkl-f); "
                         "default: every method of the run")
    ap.add_argument("--out", default=None, help="FILE.csv or FILE.json (default: CSV on standard output)")
    ap.add_argument("--debug", action="store_true", help="show Python tracebacks on errors")
    ap.add_argument("inputs", nargs="+", help="frames (stems or crop files) or folders of them")
    a = ap.parse_args(argv)

    def go():
        from rgbdpose.atomic import write_text
        from rgbdpose.errors import ExperimentError
        from rgbdpose.inference import PoseModel, read_crop

        if a.out and Path(a.out).suffix not in (".csv", ".json"):
            raise ExperimentError(f"--out {a.out}: expected a .csv or .json file name")
        stems = find_frames(a.inputs)
        by_group: dict[str, list[str]] = {}
        for s in stems:
            by_group.setdefault(_category_of(s, a.category), []).append(s)
        rows = []
        for group, members in by_group.items():
            model = PoseModel.load(a.run, group)
            methods = model.methods if not a.methods else model.resolve_methods(a.methods.split(","))
            pred = model.predict_batch([read_crop(s) for s in members])
            for i, s in enumerate(members):
                rows.append({"frame": s, "category": group, **{m: round(float(pred[m][i]), 3) for m in methods}})
        if a.out and a.out.endswith(".json"):
            text = json.dumps(rows, indent=1) + "\n"
        else:
            buf = io.StringIO()
            fields = list(dict.fromkeys(k for r in rows for k in r))
            w = csv.DictWriter(buf, fieldnames=fields)
            w.writeheader()
            w.writerows(rows)
            text = buf.getvalue()
        if a.out:
            write_text(a.out, text)
            print(f"{len(rows)} frames -> {a.out}", file=sys.stderr)
        else:
            sys.stdout.write(text)

    return run_command(go, a.debug)
