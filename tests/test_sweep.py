"""Sweeps from the command line: Hydra's multirun on train.py.

The end-to-end cases run ``train.py -m`` in a subprocess on the tiny rendered set of
test_cli.py (2 categories x 1 instance x 6 views), from a fresh working directory, so that
every file the sweep writes can be accounted for. The in-process cases replace
``run_training`` by a recorder and check the plumbing (which jobs, which folders, which
errors) without any computation.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import rgbdpose.experiment
from rgbdpose import cli
from rgbdpose.experiment.reporting import tensorboard_run
from tests.cli_helpers import SMALL, assert_user_error

REPO = Path(__file__).resolve().parent.parent
# The sweep's settings: SMALL with TensorBoard on (the HParams check) and three methods.
SWEEP_SMALL = [*SMALL, "report.tensorboard=true", "methods=[dhog,gsgb,mkr]"]


def train_in(cwd: Path, *args, timeout=300):
    """``python train.py ARGS`` with ``cwd`` as the working directory (not the repository)."""
    cmd = [sys.executable, str(REPO / "train.py"), *args]
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def means(run: Path) -> dict:
    return {k: v["mean"] for k, v in json.loads((run / "metrics.json").read_text())["methods"].items()}


def hparams(tb: Path) -> dict:
    """The hyperparameters of a run's TensorBoard HParams session."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    ea = EventAccumulator(str(tb))
    ea.Reload()
    blob = ea.PluginTagToContent("hparams")["_hparams_/session_start_info"]
    info = plugin_data_pb2.HParamsPluginData.FromString(blob).session_start_info
    return {k: v.string_value if v.HasField("string_value") else v.number_value for k, v in info.hparams.items()}


def experiment(tb: Path):
    """The experiment summary (the column list) of a run's TensorBoard HParams session."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    ea = EventAccumulator(str(tb))
    ea.Reload()
    blob = ea.PluginTagToContent("hparams")["_hparams_/experiment"]
    return plugin_data_pb2.HParamsPluginData.FromString(blob).experiment


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, tiny_root):
    """A two-run sweep over kernels.normalize, with a relative out= and cache in a fresh folder."""
    cwd = tmp_path_factory.mktemp("work")
    p = train_in(cwd, "-m", "kernels.normalize=cosine,none", f"data.root={tiny_root}", *SWEEP_SMALL,
                 "data.cache_dir=cache", "out=sweep")
    assert p.returncode == 0, (p.stdout[-3000:], p.stderr[-3000:])
    return cwd, p


def test_two_run_sweep_makes_two_run_folders_that_differ_in_the_swept_setting(sweep):
    cwd, p = sweep
    # The working directory did not change and holds nothing but the cache and the sweep.
    assert sorted(os.listdir(cwd)) == ["cache", "sweep"]
    root = cwd / "sweep"
    # each run folder is named by what differs: its swept override
    assert sorted(os.listdir(root)) == ["kernels.normalize=cosine", "kernels.normalize=none", "multirun.yaml"]
    for num, value in ((0, "cosine"), (1, "none")):
        run = root / f"kernels.normalize={value}"
        assert (run / "metrics.json").is_file() and (run / "predictions.csv").is_file()
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        assert cfg["kernels"]["normalize"] == value
        assert Path(cfg["out"]) == Path("sweep") / f"kernels.normalize={value}"  # out is the run's own folder
        assert f"kernels.normalize={value}" in yaml.safe_load((run / ".hydra" / "overrides.yaml").read_text())
        # one TensorBoard root: sweep/; the run's events in a folder named for it
        assert [d.name for d in (run / "tb").iterdir()] == [run.name]
        assert hparams(tensorboard_run(run))["normalize"] == value
    cos, none = root / "kernels.normalize=cosine", root / "kernels.normalize=none"
    # every run logs the same hparam columns (TensorBoard takes them from the first run it reads),
    # the swept one first and marked as differing (the dashboard shows it); metric columns only
    # of the sweep's methods
    for run in (cos, none):
        exp = experiment(tensorboard_run(run))
        assert exp.hparam_infos[0].name == "normalize" and exp.hparam_infos[0].differs
        assert [h.name for h in exp.hparam_infos if h.differs] == ["normalize"]
        assert {m.name.tag.split("/")[1] for m in exp.metric_infos} == {"dHOG", "gsGB", "MKR"}
        assert [m.name.tag for m in exp.metric_infos][:3] == ["hparam/dHOG/mean", "hparam/gsGB/mean", "hparam/MKR/mean"]
    assert experiment(tensorboard_run(cos)) == experiment(tensorboard_run(none))
    assert list(hparams(tensorboard_run(cos))) == list(hparams(tensorboard_run(none)))
    a, b = means(cos), means(none)
    assert a["dHOG"] == b["dHOG"]  # the depth kernel alone is the same kernel under both settings
    assert a["MKR"] != b["MKR"]  # the combination is not
    # One cache for the sweep: the second run reuses the first run's descriptors and embeddings.
    cache_lines = [ln for ln in p.stdout.splitlines() if ln.startswith("cache: ")]
    assert cache_lines == [
        "cache: reused 0 finished groups, 0 feature sets, 0 embeddings and 0 groups' kernels",
        # the default rff visual kernel is remade from its mean maps each run, never reused
        "cache: reused 0 finished groups, 4 feature sets, 2 embeddings and 0 groups' kernels",
    ], cache_lines
    assert "sweep: 2 runs in sweep/ (swept: kernels.normalize)" in p.stdout


def test_joblib_launcher_gives_the_same_runs_in_parallel(sweep, tiny_root):
    cwd, _ = sweep
    p = train_in(cwd, "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "kernels.normalize=cosine,none",
                 f"data.root={tiny_root}", *SWEEP_SMALL, "data.cache_dir=cache", "out=parallel")
    assert p.returncode == 0, (p.stdout[-3000:], p.stderr[-3000:])
    assert "Joblib.Parallel(n_jobs=2" in p.stderr
    for name in ("kernels.normalize=cosine", "kernels.normalize=none"):  # named in the worker processes too
        assert means(cwd / "parallel" / name) == pytest.approx(means(cwd / "sweep" / name), abs=1e-2)


@pytest.mark.parametrize("bad, needles", [
    ("kernels.normalize=cosine,bogus", ["kernels.normalize='bogus' is not one of", "sweep run #1"]),
    ("embeding.gb_dim=4,8", ["embeding", "Did you mean: 'embedding'", "sweep run #0"]),
    ("embedding.n_neighbors=5,many", ["embedding.n_neighbors", "'many'", "sweep run #1"]),
    ("hydra/launcher=nope", ["hydra/launcher/nope", "joblib"]),
    ("out=a,b", ["out cannot be swept"]),
])
def test_bad_sweep_value_is_one_clean_error_before_any_work(tmp_path, bad, needles):
    # The bad value is the last of the sweep: a sweep that ran job by job would start job 0 first.
    p = train_in(tmp_path, "-m", "regression.heldout=cross-elevation,loo", "data.cache_dir=cache", "out=sweep", bad)
    assert_user_error(p, *needles)
    assert os.listdir(tmp_path) == []  # no run folder, no cache, no Hydra output


def test_old_config_spelling_runs_and_equals_hydra_spelling(tmp_path, tiny_root):
    old = train_in(REPO, "--config", "configs/ablation/heldout_loo.yaml", "--cfg", "job", "seed=3")
    new = train_in(REPO, "--config-name", "ablation/heldout_loo", "--cfg", "job", "seed=3")
    assert old.returncode == 0 and new.returncode == 0, (old.stderr[-2000:], new.stderr[-2000:])
    assert old.stdout == new.stdout
    shown = yaml.safe_load(old.stdout)
    assert shown["methods"] == ["mkl-m", "mkl-learned"] and shown["regression"]["heldout"] == "loo"
    assert shown["seed"] == 3
    # ... and a real run with the old spelling, the file's methods narrowed on the command line.
    p = train_in(tmp_path, "--config", str(REPO / "configs/ablation/heldout_loo.yaml"), f"data.root={tiny_root}",
                 *SMALL, "methods=[mkl-m]", "data.cache_dir=cache", "out=run")
    assert p.returncode == 0, p.stderr[-3000:]
    cfg = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert cfg["regression"]["heldout"] == "loo" and cfg["methods"] == ["mkl-m"]
    assert set(means(tmp_path / "run")) == {"MKL-M"}


def test_config_and_config_name_together_is_an_error(tmp_path):
    p = train_in(tmp_path, "--config", "a.yaml", "--config-name", "b")
    assert_user_error(p, "--config FILE", "--config-name")


# -- in-process: the jobs Hydra runs, without computation -------------------------------------


@pytest.fixture
def recorder(monkeypatch):
    calls = []

    def fake_run_training(cfg, *a, **k):
        calls.append(cfg)
        if cfg.kernels.normalize == "trace":  # a setting no default uses: this job fails
            raise ValueError("embedding.dhog_dim=500 must be smaller than the number of training images")
        return Path(cfg.out)

    monkeypatch.setattr(rgbdpose.experiment, "run_training", fake_run_training)
    return calls


def test_sweep_runs_every_combination_in_order_with_one_folder_each(tmp_path, recorder):
    out = tmp_path / "s"
    rc = cli.train_main(["-m", "seed=0,1", "regression.alpha=range(1,4)", f"data.cache_dir={tmp_path}", f"out={out}"])
    assert rc == 0
    got = [(c.seed, c.regression.alpha, Path(c.out)) for c in recorder]
    want = [(s, float(a), out / f"seed={s},regression.alpha={a}") for s in (0, 1) for a in (1, 2, 3)]
    assert got == want
    assert all(c.data.cache_dir == str(tmp_path) for c in recorder)  # one cache for every run
    # Hydra's state is cleared: a second command in the same process works.
    assert cli.train_main(["seed=5", f"data.cache_dir={tmp_path}", f"out={tmp_path / 'one'}"]) == 0
    assert recorder[-1].seed == 5 and Path(recorder[-1].out) == tmp_path / "one"


def test_a_failed_run_does_not_stop_the_sweep_and_is_named(tmp_path, recorder, capsys):
    rc = cli.train_main(["-m", "kernels.normalize=trace,cosine", f"data.cache_dir={tmp_path}", f"out={tmp_path / 's'}"])
    assert rc == cli.EXIT_USER_ERROR
    assert [c.kernels.normalize for c in recorder] == ["trace", "cosine"]  # the second still ran
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1 and "dhog_dim=500" in errors[0] and "sweep run #0" in errors[0], err
    assert "Traceback" not in err


def test_default_run_folder_is_runs_timestamp(tmp_path, recorder, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.train_main(["data.cache_dir=cache"]) == 0
    assert cli.train_main(["-m", "seed=0,1", "data.cache_dir=cache"]) == 0
    single, first, second = (Path(c.out) for c in recorder)
    assert single.parent == Path("runs") and len(single.name) == len("20261216-120000")
    assert first.parent.parent == Path("runs") and (first.name, second.name) == ("seed=0", "seed=1")
    assert first.parent == second.parent
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]  # no outputs/ or multirun/


def test_sweep_without_m_names_the_fix(tmp_path, recorder, capsys):
    assert cli.train_main(["seed=0,1", f"out={tmp_path / 'x'}"]) == cli.EXIT_USER_ERROR
    assert "add -m to sweep" in capsys.readouterr().err
    assert recorder == []


def test_eval_cli_reproduces_a_sweep_run(sweep):
    cwd, _ = sweep
    run = cwd / "sweep" / "kernels.normalize=none"
    before = means(run)
    p = subprocess.run([sys.executable, str(REPO / "eval.py"), "--run", str(run), "progress=false"], cwd=cwd,
                       capture_output=True, text=True, timeout=300, env={**os.environ, "MPLBACKEND": "Agg"})
    assert p.returncode == 0, p.stderr[-3000:]
    assert means(run) == pytest.approx(before, abs=1e-9)
    bad = subprocess.run([sys.executable, str(REPO / "eval.py"), "--run", str(run), "seed=0,1"], cwd=cwd,
                         capture_output=True, text=True, timeout=120)
    assert_user_error(bad, "eval.py re-evaluates one run")


def test_torchrun_ranks_above_0_write_nothing_and_refuse_sweeps(tmp_path, recorder, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("WORLD_SIZE", "2")
    assert cli.train_main(["data.cache_dir=cache"]) == 0
    assert recorder[0].out == "."  # rank 0's folder comes by broadcast in run_training
    assert list(tmp_path.iterdir()) == []  # no runs/<timestamp>/.hydra of its own
    assert cli.train_main(["-m", "seed=0,1"]) == cli.EXIT_USER_ERROR
    assert "-m cannot run under torchrun" in capsys.readouterr().err


# -- run-folder names ---------------------------------------------------------------------------


def test_run_folders_are_named_by_the_swept_overrides():
    from rgbdpose.cli.compose import run_folder_name, run_folder_names, sweep_jobs

    jobs, swept = sweep_jobs(["kernels.normalize=cosine,none", "seed=3", "out=x"], True)
    assert run_folder_names(jobs, swept) == (["kernels.normalize=cosine", "kernels.normalize=none"], 0)
    # two swept keys, in the sweep's order; the fixed ones (seed, out) are left out
    jobs, swept = sweep_jobs(["regression.heldout=cross-elevation,loo", "kernels.normalize=cosine,none"], True)
    names, width = run_folder_names(jobs, swept)
    assert width == 0 and names[0] == "regression.heldout=cross-elevation,kernels.normalize=cosine"
    assert len(set(names)) == 4
    # a number first where the sorted names would not be in the sweep's order ...
    jobs, swept = sweep_jobs(["kernels.normalize=none,cosine"], True)
    assert run_folder_names(jobs, swept) == (["0_kernels.normalize=none", "1_kernels.normalize=cosine"], 1)
    jobs, swept = sweep_jobs(["seed=range(0,11)"], True)
    names, width = run_folder_names(jobs, swept)
    assert width == 2 and names[:3] == ["00_seed=0", "01_seed=1", "02_seed=2"] and names[-1] == "10_seed=10"
    assert sorted(names) == names
    # ... or two jobs with one safe name, or a job with nothing swept
    jobs = [["data.root=/a/b"], ["data.root=/a_b"]]
    assert run_folder_names(jobs, ["data.root"]) == (["0_data.root=_a_b", "1_data.root=_a_b"], 1)
    assert run_folder_names([["seed=1"]], []) == (["0"], 1)
    # lists and odd characters made safe for the file system
    assert run_folder_name(["methods=[mkr,gsgb]", "x.y='a b'", "+new=1"], ["methods", "x.y", "+new"]) \
        == "methods=mkr+gsgb,x.y=ab,new=1"
    assert run_folder_name(["a=x/y:z*"], ["a"]) == "a=x_y_z_"
    assert run_folder_name(["seed=1"], ["seed"], 7, 3) == "007_seed=1"
    assert len(run_folder_name([f"k={'v' * 400}"], ["k"])) <= 150


def test_every_job_is_told_the_swept_keys_and_the_methods_of_any_job(tmp_path, monkeypatch):
    got = []
    monkeypatch.setattr(rgbdpose.experiment, "run_training", lambda cfg, **k: got.append((cfg, k.get("sweep"))))
    rc = cli.train_main(["-m", "methods=[gsgb],[mkr,dhog]", "seed=2", f"data.cache_dir={tmp_path}", f"out={tmp_path / 's'}"])
    assert rc == 0 and [list(c.methods) for c, _ in got] == [["gsgb"], ["mkr", "dhog"]]
    assert sorted(os.listdir(tmp_path / "s")) == ["methods=gsgb", "methods=mkr+dhog", "multirun.yaml"]
    # the same for both: the metric columns of every method any job runs, in registry order
    assert [info for _, info in got] == [{"keys": ["methods"], "methods": ["dHOG", "gsGB", "MKR"]}] * 2
    got.clear()  # one run without -m: no sweep
    assert cli.train_main(["seed=1", f"data.cache_dir={tmp_path}", f"out={tmp_path / 'one'}"]) == 0
    assert got[0][1] is None
