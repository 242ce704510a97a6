"""Composing the config with Hydra and handing a command line to it.

The config is three layers, as in :func:`rgbdpose.config.load_config`: the schema
(:class:`rgbdpose.config.Config`, registered in Hydra's ConfigStore), a YAML file, then the
``key=value`` overrides in Hydra's grammar. :func:`register` stores the first two as the primary
config; :func:`compose_all` composes and validates every job of a sweep before any work;
:func:`launch` runs ``hydra.main``, whose job function finds its folder with :func:`job_config`.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
import sys
from pathlib import Path
from typing import Callable

__all__ = [
    "DEFAULT_CONFIG", "config_file", "parse_overrides", "sweep_jobs", "compose_all", "writable",
    "register", "file_content", "launch", "hydra_args", "job_dir", "job_config",
    "run_folder_name", "run_folder_names", "sweep_subdir", "sweep_info", "job_sweep", "SWEEP_ENV",
]

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "default.yaml"

#: Name of the primary config in Hydra's ConfigStore: the schema, then the YAML file's content.
PRIMARY = "rgbdpose"
HYDRA_VERSION_BASE = "1.3"
GRAMMAR_URL = "https://hydra.cc/docs/advanced/override_grammar/basic/"


def _default_config_path() -> Path | None:
    for cand in (Path("configs/default.yaml"), DEFAULT_CONFIG):
        if cand.is_file():
            return cand
    return None


def config_file(args) -> Path | None:
    """The YAML file named by ``--config FILE`` or by Hydra's ``--config-name/--config-path``."""
    from rgbdpose.config import ConfigError

    name = getattr(args, "config_name", None)
    folder = getattr(args, "config_path", None)
    if args.config is not None:
        if name is not None or folder is not None:
            raise ConfigError("give either --config FILE or --config-name NAME [--config-path DIR], not both")
        return Path(args.config)
    if name is None:
        if folder is not None:
            raise ConfigError("--config-path needs --config-name (the file's name in that folder)")
        return _default_config_path()
    if folder is None:
        folder = Path("configs") if Path("configs").is_dir() else DEFAULT_CONFIG.parent
    path = Path(folder) / name
    return path if path.suffix in (".yaml", ".yml") else path.with_name(path.name + ".yaml")


def _hydra_error(e: Exception, where: str = ""):
    """One-line :class:`ConfigError` for an error Hydra raised while parsing or composing."""
    from hydra.errors import MissingConfigException
    from omegaconf.errors import OmegaConfBaseException

    from rgbdpose.config import ConfigError, explain_config_error

    suffix = f" ({where})" if where else ""
    for err in (e.__cause__, e):  # a bad key or type: Hydra wraps OmegaConf's error
        if isinstance(err, OmegaConfBaseException):
            return ConfigError(f"{explain_config_error(err, 'in the command-line overrides')}{suffix}")
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    msg = lines[0] if lines else type(e).__name__
    if isinstance(e, MissingConfigException):  # e.g. hydra/launcher=nope: name the options
        opts, collect = [], False
        for ln in lines[1:]:
            if ln.startswith("Available options"):
                collect = True
            elif ln.startswith("Config search path"):
                break
            elif collect:
                opts.append(ln)
        if opts:
            msg += f"; available: {', '.join(opts)}"
    elif msg.startswith("Ambiguous value"):
        msg += ": add -m to sweep over the values, write key=[a,b] for a list or key='a,b' for a string"
    return ConfigError(f"{msg}{suffix}")


def parse_overrides(overrides: list[str]):
    """Hydra's parse of each override; a malformed one is named in a one-line error."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import OverrideParseException

    from rgbdpose.config import ConfigError

    parser = OverridesParser.create()
    parsed = []
    for item in overrides:
        try:
            parsed.extend(parser.parse_overrides([item]))
        except OverrideParseException as e:
            if "=" not in item and not item.startswith("~"):
                raise ConfigError(f"override {item!r} is not of the form key=value") from None
            lines = [ln for ln in str(e).strip().splitlines() if not ln.startswith(("Error parsing", "See http"))]
            raise ConfigError(f"bad override {item!r}: {(lines or ['?'])[0]} (the grammar: {GRAMMAR_URL})") from None
    return parsed


def sweep_jobs(overrides: list[str], multirun: bool) -> tuple[list[list[str]], list[str]]:
    """The overrides of each job a sweep will run, in the order of Hydra's basic sweeper.

    Returns:
        ``(jobs, swept)``: one override list per job (a single job without ``-m``), and the
        keys that take more than one value. This only lists the jobs, to validate them up
        front; Hydra's sweeper runs them.
    """
    parsed = parse_overrides(overrides)
    if not multirun:
        return [list(overrides)], []
    choices: dict[str, list[str]] = {}  # like the basic sweeper: one entry per key, the last one wins
    for ov in parsed:
        key = ov.get_key_element()
        if ov.is_sweep_override() and ov.is_discrete_sweep():
            choices[key] = [f"{key}={v}" for v in ov.sweep_string_iterator()]
        elif ov.is_sweep_override():  # an interval: only a sweeper plugin can sample it
            choices.pop(key, None)
        else:
            choices[key] = [f"{key}={ov.get_value_element_as_str()}"]
    swept = [k for k, v in choices.items() if len(v) > 1]
    return [list(job) for job in itertools.product(*choices.values())], swept


def _override_key(item: str) -> str:
    return item.split("=", 1)[0]


def _safe(text: str) -> str:
    """One override's ``key=value`` made a file name: list brackets and quotes dropped, commas
    inside a value as ``+``, anything but letters, digits and ``._=+-`` as ``_``."""
    key, _, value = text.partition("=")
    value = re.sub(r"[\[\]()'\" ]", "", value).replace(",", "+")
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", f"{key.lstrip('+~')}={value}")


#: The longest run-folder name, prefix included (file systems allow 255 bytes).
MAX_NAME = 150


def run_folder_name(job: list[str], swept: list[str], num: int = 0, width: int = 0) -> str:
    """The run folder of one sweep job: its overrides of the swept keys, ``,``-joined, made safe.

    ``width`` > 0 puts the job number first, zero-padded to ``width`` digits
    (``0_kernels.normalize=cosine``); a job with no swept override is named by its number.
    """
    name = ",".join(_safe(o) for o in job if _override_key(o) in set(swept))
    if width > 0 or not name:
        name = f"{num:0{max(width, 1)}d}" + (f"_{name}" if name else "")
    return name[:MAX_NAME]


def run_folder_names(jobs: list[list[str]], swept: list[str]) -> tuple[list[str], int]:
    """The run folders of a sweep's jobs, and the width of the job-number prefix (0: none).

    Named by what differs: the swept overrides alone (``kernels.normalize=none``). The job number
    comes first only where the names alone would not do: two jobs with one name (after making
    them safe, or cut to ``MAX_NAME``), a job with no swept override, or names whose sorted order
    (TensorBoard's, ``ls``'s) is not the sweep's order (``seed=10`` before ``seed=2``).
    """
    names = [run_folder_name(job, swept, num) for num, job in enumerate(jobs)]
    plain = [",".join(_safe(o) for o in job if _override_key(o) in set(swept)) for job in jobs]
    if all(plain) and len(set(names)) == len(names) and sorted(names) == names \
            and all(len(p) <= MAX_NAME for p in plain):
        return names, 0
    width = len(str(max(len(jobs) - 1, 0)))
    return [run_folder_name(job, swept, num, width) for num, job in enumerate(jobs)], width


def _run_folder_resolver(num, task, swept, width) -> str:
    return run_folder_name([str(o) for o in task], [str(k) for k in swept], int(num), int(width))


def sweep_subdir(jobs: list[list[str]], swept: list[str]) -> str:
    """``hydra.sweep.subdir`` naming each job's folder as :func:`run_folder_names` does.

    Hydra resolves it in the job (a worker process under ``hydra/launcher=joblib``), from the
    job's number and its own overrides (``hydra.overrides.task``).
    """
    _, width = run_folder_names(jobs, swept)
    keys = ",".join(f"'{k}'" for k in swept)
    return f"${{rgbdpose_run_folder:${{hydra.job.num}},${{hydra.overrides.task}},[{keys}],{width}}}"


def _register_resolver() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("rgbdpose_run_folder"):
        OmegaConf.register_new_resolver("rgbdpose_run_folder", _run_folder_resolver)


#: The environment variable (``hydra.job.env_set``) that tells each job of a sweep about the sweep.
SWEEP_ENV = "RGBDPOSE_SWEEP"


def sweep_info(configs, swept: list[str]) -> dict:
    """What every run of a sweep logs alike: the swept config keys and the methods of any job.

    Returns:
        ``{"keys": [...], "methods": [...]}``: the swept keys as config paths, in the sweep's
        order, and the ``metrics.json`` keys of the methods any job fits, in registry order.
    """
    from rgbdpose.regression.registry import REGISTRY

    names = {str(m) for c in configs for m in c.methods}
    return {"keys": [k.lstrip("+~") for k in swept], "methods": [m.key for m in REGISTRY if m.name in names]}


def job_sweep() -> dict | None:
    """This job's :func:`sweep_info`, passed by Hydra (``hydra.job.env_set``), or None."""
    from hydra.core.hydra_config import HydraConfig

    try:
        raw = HydraConfig.get().job.env_set.get(SWEEP_ENV)
    except ValueError:  # no Hydra job
        raw = None
    return json.loads(raw) if raw else None


def compose_all(jobs: list[list[str]], swept: list[str], multirun: bool):
    """Compose and validate the config of every job before any work.

    Returns:
        The validated configs of the jobs and the Hydra config of the first one.

    Raises:
        ConfigError: the first bad job, named by its overrides.
    """
    from hydra import compose, initialize
    from omegaconf import OmegaConf

    from rgbdpose.config import ConfigError, finalize_config

    configs, hydra_cfg = [], None
    with initialize(version_base=HYDRA_VERSION_BASE, config_path=None):
        for num, job in enumerate(jobs):
            label = ""
            if multirun:
                mine = [o for o in job if o.split("=", 1)[0] in swept]
                label = f"sweep run #{num}" + (f": {' '.join(mine)}" if mine else "")
            try:
                composed = compose(config_name=PRIMARY, overrides=job, return_hydra_config=True)
            except Exception as e:  # noqa: BLE001 - Hydra's composition errors, made one line
                raise _hydra_error(e, label) from None
            if hydra_cfg is None:
                hydra_cfg = composed.hydra
            with writable(composed):
                del composed["hydra"]
            try:
                configs.append(finalize_config(composed))
            except ConfigError as e:
                raise ConfigError(f"{e} ({label})" if label else str(e)) from None
    outs = {str(OmegaConf.select(c, "out")) for c in configs}
    if len(outs) > 1:
        raise ConfigError("out cannot be swept: in a sweep it names the parent folder of the runs (<out>/<swept values>)")
    return configs, hydra_cfg


@contextlib.contextmanager
def writable(cfg):
    """Lift OmegaConf's read-only and struct flags for a block (Hydra sets both)."""
    from omegaconf import open_dict, read_write

    with read_write(cfg), open_dict(cfg):
        yield cfg


def register(content: dict, hydra_settings: dict) -> None:
    """Store the primary config: the schema, the file's content on top, Hydra's settings."""
    from hydra.core.config_store import ConfigStore

    from rgbdpose.config import SCHEMA_NAME, register_schema

    register_schema()
    node = {
        # _self_ after the schema: the file overrides the schema's defaults; Hydra leaves
        # logging to us (one line per message, as before).
        "defaults": [
            SCHEMA_NAME, "_self_",
            {"override hydra/hydra_logging": "none"}, {"override hydra/job_logging": "none"},
        ],
        **content,
        "hydra": hydra_settings,
    }
    ConfigStore.instance().store(name=PRIMARY, node=node)


def file_content(path: Path | None) -> dict:
    """The YAML file's own keys, checked against the schema first (errors name the file)."""
    from omegaconf import OmegaConf

    from rgbdpose.config import load_config

    if path is None:
        return {}
    # a missing file, a typo or a bad value in it: one line naming the file. A file that asks for
    # data.root (require_root) is checked with a stand-in root: the command line gives the real one.
    raw = OmegaConf.load(path) if path.is_file() else None
    needs_root = raw is not None and OmegaConf.select(raw, "data.require_root", default=False)
    load_config(path, ["data.root=<given on the command line>"] if needs_root else None)
    from rgbdpose.config import drop_retired

    content = drop_retired(OmegaConf.to_container(OmegaConf.load(path), resolve=False), f"in {path}")
    return content or {}


def launch(task: Callable, argv: list[str]) -> None:
    """Hand the command line to Hydra (``hydra.main``); its errors come back as exceptions."""
    import hydra

    _register_resolver()
    app = hydra.main(version_base=HYDRA_VERSION_BASE, config_path=None, config_name=PRIMARY)(task)
    saved_argv, saved_env = sys.argv, os.environ.get("HYDRA_FULL_ERROR")
    sys.argv = [sys.argv[0], *argv]
    # Hydra prints errors itself unless HYDRA_FULL_ERROR is set; set, they reach run_command,
    # which prints the one-line message.
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        app()
    finally:
        sys.argv = saved_argv
        if saved_env is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = saved_env


def hydra_args(args, overrides: list[str]) -> list[str]:
    """Hydra's own command line: ``-m``, ``--cfg``/``--resolve``, then the overrides."""
    out = ["-m"] if getattr(args, "multirun", False) else []
    if args.cfg:
        out += ["--cfg", args.cfg] + (["--resolve"] if args.resolve else [])
    return out + list(overrides)


def job_dir() -> tuple[str, str]:
    """This job's folder as Hydra made it, and a label (``sweep run #N in DIR``) or ``""``."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hc = HydraConfig.get()
    if hc.mode == RunMode.MULTIRUN:
        folder = os.path.join(hc.sweep.dir, hc.sweep.subdir)
        return folder, f"sweep run #{hc.job.num} in {folder}"
    return str(hc.run.dir), ""


def job_config(cfg):
    """The typed run config of this job (:class:`rgbdpose.config.Config`), with ``out`` set to its
    folder: the composed config validated and built once, here, for the experiment."""
    from rgbdpose.config import finalize_config, settings

    out, label = job_dir()
    with writable(cfg):
        cfg.out = out
    return settings(finalize_config(cfg)), label


# At import: a launcher's worker process (joblib) imports this module with the job function,
# and resolves hydra.sweep.subdir there.
_register_resolver()
