"""train.py / eval.py end to end on a tiny rendered turntable set.

One session-scoped render (2 categories × 1 instance × 8 views × 3 videos) serves every test.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from rgbdpose.config import load_config
from rgbdpose.experiment import run_evaluation, run_training

REPO = Path(__file__).resolve().parents[1]
#: The methods the small runs fit: every weighting on the image kernels.
WEIGHTINGS = ["dhog", "gsgb", "mkr", "mkl-f", "mkl-m", "mkl-learned", "mkl-avg", "mkl-ca", "mkl-alignf", "mkl-pwmk",
              "mkl-select"]
SMALL = [
    "data.turntable.categories=[coffee_mug,food_box]",
    "data.turntable.instances_per_category=1",
    "data.turntable.views_per_video=8",
    "embedding.gb_dim=8",
    "embedding.dhog_dim=4",
    "embedding.n_neighbors=5",
    "regression.learned.steps=20",
    # every weighting on the image kernels, the MKL literature's too (torchrun against one process)
    "methods=[" + ",".join(WEIGHTINGS) + "]",
    # every value learned MKL can learn (λ and both bandwidths besides η; the default learns η only)
    "regression.learned.learn_alpha=true",
    "regression.learned.learn_bandwidths=true",
    "progress=false",
    "report.n_arrow_samples=4",
]
SIX = ["dHOG", "gsGB", "MKR", "MKL-F", "MKL-M", "MKL-learned"]


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _cfg(cache_dir, out, extra=()):
    return load_config(REPO / "configs" / "default.yaml", SMALL + [f"data.cache_dir={cache_dir}", f"out={out}", *extra])


def _methods(path):
    m = json.loads(Path(path).read_text())
    return m["methods"], m["weights"]


def _approx(a, b, tol=1e-2):
    """Nested equality of metrics, numbers to ``tol`` (percent): processes with other thread
    counts sum in another order, which moves angles by ~1e-3 degrees."""
    if isinstance(a, dict):
        assert set(a) == set(b)
        for k in a:
            _approx(a[k], b[k], tol)
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _approx(x, y, tol)
    elif isinstance(a, (int, float)):
        assert a == pytest.approx(b, abs=tol)
    else:
        assert a == b


@pytest.fixture(scope="session")
def first_run(cache_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "a"
    run_training(_cfg(cache_dir, out, ["threads=2"]), echo=lambda *_: None)  # one process, two threads
    return out


@pytest.fixture(scope="module")
def exact_run(cache_dir, tmp_path_factory):
    """The first run with the exact set kernel, whose visual bandwidth is searched and learned
    (the default rff kernel has one bandwidth)."""
    out = tmp_path_factory.mktemp("run") / "exact"
    run_training(_cfg(cache_dir, out, ["threads=2", "kernels.set_kernel=exact"]), echo=lambda *_: None)
    return out


def test_run_writes_every_artifact(first_run):
    m = json.loads((first_run / "metrics.json").read_text())
    assert set(SIX) <= set(m["methods"])
    for key in SIX:
        s = m["methods"][key]
        assert 0 <= s["median"] <= 100 and 0 <= s["mean"] <= 100
        assert set(s["per_category"]) == {"coffee_mug", "food_box"}
        assert sum(c["n"] for c in s["per_category"].values()) == m["protocol"]["n_test"] == 16
    assert m["protocol"] == {"train_videos": [1, 4], "test_videos": [2], "n_train": 32, "n_test": 16, "model_level": "category"}
    w = m["weights"]["MKL-F"]["coffee_mug"]
    assert w["rgb"] + w["depth"] == pytest.approx(1.0)
    assert (first_run / "config.yaml").is_file()
    for g in ("coffee_mug", "food_box"):
        ckpt = torch.load(first_run / "models" / f"{g}.pt", weights_only=True)
        assert set(ckpt["methods"]) == set(WEIGHTINGS)
    rows = (first_run / "predictions.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 16 * len(WEIGHTINGS)
    for name in ("per_category", "polar_predictions", "pose_arrows", "weight_sweep"):
        assert (first_run / "figures" / f"{name}.png").stat().st_size > 5000
    # the pooled kernel-weight sweep is in the metrics; the test-video oracle picks η per group, so
    # it is at least as good as every common η, and it is never listed as a method
    sweep = m["weight_sweep"]
    assert sweep["eta_rgb"] == pytest.approx([i / 10 for i in range(11)])
    assert m["oracle"]["mean"] >= max(sweep["mean_accuracy"]) - 1e-9
    assert set(m["oracle"]["eta_rgb"]) == {"coffee_mug", "food_box"} and "oracle" not in m["methods"]
    # every method's chosen hyperparameters, per group, from the training videos' grid
    for key in SIX:
        for g, h in m["hyperparameters"][key].items():
            assert h["alpha"] > 0 and h["rgb_scale"] > 0 and h["depth_scale"] > 0
    assert set(m["kernel_stats"]["food_box"]) == {"K", "G", "K_test", "G_test"}
    # each fused method against gsGB, with a paired bootstrap interval around the observed difference
    for key in ("MKR", "MKL-F", "MKL-M", "MKL-learned"):
        d = m["significance"][key]
        assert d["diff"] == pytest.approx(m["methods"][key]["mean"] - m["methods"]["gsGB"]["mean"], abs=1e-9)
        assert d["low"] <= d["diff"] <= d["high"]
    # the chosen values are in the run's config.yaml too (as comments: it still loads as a config)
    text = (first_run / "config.yaml").read_text()
    assert "# Chosen on the training videos" in text and "MKL-F (RGB+D)" in text


def test_metrics_are_written_once_and_do_not_depend_on_the_figures(cache_dir, tmp_path, monkeypatch, first_run):
    import rgbdpose.experiment.artifacts as artifacts

    written = []
    real = artifacts.write_json
    monkeypatch.setattr(artifacts, "write_json", lambda path, obj: written.append(path) or real(path, obj))
    out = tmp_path / "nofig"
    run_training(_cfg(cache_dir, out, ["report.figures=false", "report.tensorboard=false"]), echo=lambda *_: None)
    assert written == [out / "metrics.json"]
    a, b = (json.loads((d / "metrics.json").read_text()) for d in (first_run, out))
    assert b["weight_sweep"] == a["weight_sweep"] and b["methods"] == a["methods"]


def test_tensorboard_holds_metrics_learning_and_figures(exact_run):
    first_run = exact_run
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rgbdpose.experiment.reporting import FIGURES_GROUP, tensorboard_run

    # the run's events in a folder named for the run: tensorboard --logdir RUN/tb lists it by name
    assert [p.name for p in (first_run / "tb").iterdir()] == [first_run.name]
    ea = EventAccumulator(str(tensorboard_run(first_run)), size_guidance={"images": 0, "scalars": 0})
    ea.Reload()
    tags = ea.Tags()
    m = json.loads((first_run / "metrics.json").read_text())
    mean = ea.Scalars("hparam/MKL-F/mean")[0].value  # an HParams metric; the table is text
    assert mean == pytest.approx(m["methods"]["MKL-F"]["mean"], rel=1e-5)
    assert not [t for t in tags["scalars"] if t.startswith(("metrics/", "kernels/"))]  # no one-point cards
    # every scalar is a curve, but for the HParams metrics (which the HParams tab reads from scalars)
    for t in tags["scalars"]:
        values = [e.value for e in ea.Scalars(t)]
        assert t.startswith("hparam/") or (len(values) > 1 and len(set(values)) > 1), t
    assert {"headline/1_results/text_summary", "headline/2_accuracy_per_category/text_summary",
            "headline/3_weights_alpha_scales/text_summary", "kernels/stats/text_summary"} <= set(tags["tensors"])
    # the headline table sorts first among the text cards
    assert sorted(t for t in tags["tensors"] if t.endswith("text_summary"))[0] == "headline/1_results/text_summary"
    learn = [t for t in tags["scalars"] if t.startswith("MKL-learned/") and t.endswith("/loss") and "rgb_search" not in t]
    # the inner optimisations of every evaluation of the visual-scale search, one after the other
    n = len(ea.Scalars(learn[0]))
    assert learn and n >= 20 + 1
    # every learned hyperparameter is a curve beside eta and the loss, per category
    prefix = learn[0][: -len("loss")]
    for name in ("eta_rgb", "log10_alpha", "log10_rgb_scale", "log10_depth_scale"):
        assert len(ea.Scalars(prefix + name)) == n, name
    assert prefix + "eta_depth" not in tags["scalars"]  # 1 - eta_rgb: its mirror image is no second curve
    assert prefix + "lr" not in tags["scalars"]  # L-BFGS's constant step size is no curve
    # no chosen value that means nothing: dHOG has no visual scale, gsGB no depth scale
    assert not {"hparam/dHOG/rgb_scale", "hparam/gsGB/depth_scale"} & set(tags["scalars"])
    assert {"hparam/dHOG/depth_scale", "hparam/gsGB/rgb_scale"} <= set(tags["scalars"])
    assert len(ea.Scalars(prefix + "rgb_search/rgb_scale")) >= 2
    # the figures' group sorts first in the Time Series tab (a digit before the methods' capitals)
    assert {f"{FIGURES_GROUP}/per_category", f"{FIGURES_GROUP}/pose_arrows"} <= set(tags["images"])
    assert sorted([*tags["images"], *tags["scalars"]])[0].startswith(FIGURES_GROUP + "/")


def test_constant_curves_are_left_out_when_only_eta_is_learned(cache_dir, tmp_path):
    """The default learns η alone: λ and the scales are flat lines, so they are no cards (the chosen values are text)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rgbdpose.experiment.reporting import tensorboard_run

    out = tmp_path / "eta-only"
    run_training(_cfg(cache_dir, out, ["methods=[gsgb,mkl-learned]", "regression.learned.learn_alpha=false",
                                       "regression.learned.learn_bandwidths=false", "report.figures=false",
                                       "report.projector=false", "report.weight_sweep_points=0"]), echo=lambda *_: None)
    ea = EventAccumulator(str(tensorboard_run(out)), size_guidance={"scalars": 0})
    ea.Reload()
    curves = {t.split("/", 2)[2] for t in ea.Tags()["scalars"] if t.startswith("MKL-learned/")}
    assert {"loss", "eta_rgb"} <= curves
    assert not curves & {"eta_depth", "log10_alpha", "log10_rgb_scale", "log10_depth_scale", "lr"}
    assert "headline/3_weights_alpha_scales/text_summary" in ea.Tags()["tensors"]  # the chosen λ and scales


def test_guarded_histories_reach_tensorboard_beside_their_start(tmp_path):
    """mkl-ard / mkl-depth-e2e histories: objective and monitor side by side, the mkl-learned start apart;
    no mirror-image or flat curve, and the best and stopped steps as text."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rgbdpose.experiment.reporting import log_history
    from rgbdpose.report import TensorBoardLogger

    hist = {"objective": [0.5, 0.4, 0.45], "monitor": [0.6, 0.55, 0.58], "penalty": [0.0] * 3, "lr": [0.05] * 3,
            "weights": [[0.5, 0.5], [0.6, 0.4], [0.7, 0.3]], "rgb_log_scales": [[0.0, 0.1]] * 3,
            "best_step": 1, "stopped_step": 2, "start": {"loss": [1.0, 0.9], "weights": [[0.5, 0.5], [0.4, 0.6]]}}
    with TensorBoardLogger(tmp_path / "tb") as tb:
        log_history(tb, hist, "MKL-ARD/duck", ("rgb", "depth"))
    ea = EventAccumulator(str(tmp_path / "tb"), size_guidance={"scalars": 0, "tensors": 0})
    ea.Reload()
    tags = ea.Tags()
    assert [e.value for e in ea.Scalars("MKL-ARD/duck/monitor")] == pytest.approx(hist["monitor"])
    assert len(ea.Scalars("MKL-ARD/duck/objective")) == 3
    assert [e.value for e in ea.Scalars("MKL-ARD/duck/eta_K")] == pytest.approx([0.5, 0.6, 0.7])
    assert len(ea.Scalars("MKL-ARD/duck/start/loss")) == 2 and "MKL-ARD/duck/rgb_log_scales" in tags["histograms"]
    assert not {"MKL-ARD/duck/eta_G", "MKL-ARD/duck/penalty", "MKL-ARD/duck/lr", "MKL-ARD/duck/best_step",
                "MKL-ARD/duck/start/eta_depth"} & set(tags["scalars"])
    (txt,) = ea.Tensors("MKL-ARD/duck/stopping/text_summary")
    assert txt.tensor_proto.string_val[0].decode() == "best step 1, stopped at step 2, of 3 evaluations"


def _hashes(run_dir: Path) -> dict:
    """sha256 of every file of a run, by relative path, leaving out what eval writes."""
    import hashlib

    return {
        str(p.relative_to(run_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file() and p.relative_to(run_dir).parts[0] != "eval"
    }


def test_eval_writes_its_own_folder_and_leaves_training_files_alone(first_run, cache_dir):
    before = _hashes(first_run)
    assert {"metrics.json", "predictions.csv", "config.yaml", "models/coffee_mug.pt"} <= set(before)
    trained, _ = _methods(first_run / "metrics.json")
    # eval.py itself, on the training's test video: the same numbers, in eval/videos-2/
    done = subprocess.run(
        [sys.executable, "eval.py", "--run", str(first_run), "progress=false"],
        cwd=REPO, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert _hashes(first_run) == before
    out = first_run / "eval" / "videos-2"
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "metrics.json", "predictions.csv"]
    again, _ = _methods(out / "metrics.json")
    for k in SIX:
        assert again[k]["mean"] == pytest.approx(trained[k]["mean"], abs=1e-9)
        _approx(again[k]["per_category"], trained[k]["per_category"], tol=1e-9)
    train_rows = sorted((first_run / "predictions.csv").read_text().splitlines())
    assert sorted((out / "predictions.csv").read_text().splitlines()) == train_rows
    # another video: its own folder, its own images; the training files still untouched
    cfg = load_config(first_run / "config.yaml", ["progress=false", "data.test_videos=[4]"])
    m4 = run_evaluation(first_run, cfg, echo=lambda *_: None)
    assert _hashes(first_run) == before
    on_disk = json.loads((first_run / "eval" / "videos-4" / "metrics.json").read_text())
    assert on_disk["methods"] == m4["methods"]
    assert on_disk["protocol"]["test_videos"] == [4] and on_disk["protocol"]["n_test"] == 16
    rows = (first_run / "eval" / "videos-4" / "predictions.csv").read_text().strip().splitlines()[1:]
    assert len(rows) == 16 * len(WEIGHTINGS) and {r.split(",")[3] for r in rows} == {"4"}
    # video 4 is a training video: the fits have seen these images, so they score higher
    assert m4["methods"]["gsGB"]["mean"] > trained["gsGB"]["mean"]


def test_same_seed_same_metrics_and_resume(first_run, cache_dir, tmp_path):
    out = tmp_path / "b"
    lines = []
    run_training(_cfg(cache_dir, out), echo=lines.append)
    # the default rff visual kernel is remade from the cached embeddings' mean maps (no kernel
    # cache entry), and gives the first run's results to the bit
    assert any("and 0 groups' kernels" in x for x in lines), lines
    a, wa = _methods(first_run / "metrics.json")
    b, wb = _methods(out / "metrics.json")
    assert a == b and wa == wb
    pa = (first_run / "predictions.csv").read_text()
    assert (out / "predictions.csv").read_text() == pa
    # a second call on the same folder reuses every finished group
    lines = []
    run_training(_cfg(cache_dir, out), echo=lines.append)
    assert any("reused 2 finished groups" in x for x in lines)
    assert _methods(out / "metrics.json") == (a, wa)


def test_killed_run_resumes_from_cache(cache_dir, tmp_path, first_run):
    fresh_cache = tmp_path / "cache2"
    # reuse the rendered data, but not features: copy the render only
    import shutil

    for d in cache_dir.iterdir():
        if d.name.startswith("turntable-"):
            shutil.copytree(d, fresh_cache / d.name)
    out = tmp_path / "killed"
    args = [sys.executable, "train.py", *SMALL, f"data.cache_dir={fresh_cache}", f"out={out}", "report.figures=false"]
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    t0 = time.time()
    while time.time() - t0 < 120 and proc.poll() is None:
        if list((fresh_cache / "features").glob("*.pt")) if (fresh_cache / "features").is_dir() else []:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.02)
    proc.wait(timeout=60)
    done = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    import re

    reused = re.search(r"reused (\d+) finished groups, (\d+) feature sets", done.stdout)
    assert reused and int(reused.group(1)) + int(reused.group(2)) >= 1, done.stdout[-2000:]
    _approx(_methods(out / "metrics.json"), _methods(first_run / "metrics.json"))


def _torchrun(cache_dir, out, extra=()):
    """train.py under torchrun, two gloo processes on the tiny set."""
    args = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "train.py",
        *SMALL, f"data.cache_dir={cache_dir}", f"out={out}", "report.figures=false", "device=cpu", *extra,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=300, env=env)


def test_torchrun_two_gloo_processes_match_single_process(first_run, cache_dir, tmp_path):
    """Two ranks of one thread each and one process of two threads: every method's metrics and
    weights (MKL-learned's learned values included) agree to 1e-6 (issue 31)."""
    out = tmp_path / "dist"
    done = _torchrun(cache_dir, out)
    assert done.returncode == 0, (done.stdout[-2000:], done.stderr[-2000:])
    m = json.loads((out / "metrics.json").read_text())
    assert m["run"]["processes"] == 2 and m["run"]["threads"] == 1
    single = json.loads((first_run / "metrics.json").read_text())
    assert single["run"]["processes"] == 1 and single["run"]["threads"] == 2
    _approx(_methods(out / "metrics.json"), _methods(first_run / "metrics.json"), tol=1e-6)
    _approx(m["hyperparameters"], single["hyperparameters"], tol=1e-6)


@pytest.fixture
def busy_cpu():
    """A CPU-bound process beside the test (a shared machine), killed afterwards."""
    p = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    yield p
    p.kill()
    p.wait(timeout=10)


def _torchrun_repeatedly(times, first_run, cache_dir, tmp_path):
    """Every run exits 0 and matches the single-process run. Runs after the first reuse the
    finished groups of one folder: what is repeated is the start, the gather, leaving the
    process group, and rank 0's writing of the results and TensorBoard after the others left."""
    out = tmp_path / "dist"
    expected = _methods(first_run / "metrics.json")
    for i in range(times):
        done = _torchrun(cache_dir, out)
        assert done.returncode == 0, (i, done.stdout[-2000:], done.stderr[-2000:])
        _approx(_methods(out / "metrics.json"), expected)


def test_torchrun_exits_cleanly_beside_a_busy_cpu(busy_cpu, first_run, cache_dir, tmp_path):
    _torchrun_repeatedly(3, first_run, cache_dir, tmp_path)


@pytest.mark.slow
def test_torchrun_exits_cleanly_beside_a_busy_cpu_10_times(busy_cpu, first_run, cache_dir, tmp_path):
    _torchrun_repeatedly(10, first_run, cache_dir, tmp_path)


_FAILING_RANK = """
import torch
from rgbdpose.distributed import DistContext

ctx = DistContext.from_env(torch.device("cpu"))
if ctx.rank == 1:
    raise RuntimeError("rank 1 fails before the gather")
ctx.gather({"rank": ctx.rank})
ctx.close()
"""


def test_torchrun_a_failing_rank_does_not_hang_the_others(tmp_path):
    script = tmp_path / "failing_rank.py"
    script.write_text(_FAILING_RANK)
    args = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", str(script)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    t0 = time.time()
    done = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode != 0 and "rank 1 fails before the gather" in done.stderr, done.stderr[-2000:]
    assert time.time() - t0 < 120


def test_threads_are_applied_at_run_start_printed_and_restored(monkeypatch, tmp_path):
    import rgbdpose.experiment.runner as runner

    monkeypatch.setattr(runner, "resolve_data_root", lambda cfg, timer, progress: tmp_path)
    before = torch.get_num_threads()
    try:
        for value, expected in ((1, 1), (3, 3), ("auto", len(os.sched_getaffinity(0)))):
            lines = []
            cfg = load_config(None, [f"threads={value}", f"out={tmp_path / 'run'}", "progress=false"])
            run = runner.start_run(cfg, lines.append)
            assert torch.get_num_threads() == expected == run.threads
            assert f"{expected} thread(s) each" in lines[0]
        torch.set_num_threads(2)
        runner.start_run(load_config(None, [f"out={tmp_path / 'run'}"]), lambda *_: None)
        assert torch.get_num_threads() == 2  # null leaves torch's setting alone
    finally:
        torch.set_num_threads(before)


def test_run_training_gives_the_thread_count_back(monkeypatch, tmp_path):
    import rgbdpose.experiment.runner as runner

    class Stop(Exception):
        pass

    def stop(cfg, root):
        seen.append(torch.get_num_threads())
        raise Stop

    seen = []
    monkeypatch.setattr(runner, "resolve_data_root", lambda cfg, timer, progress: tmp_path)
    monkeypatch.setattr(runner, "open_datasets", stop)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with pytest.raises(Stop):
            run_training(load_config(None, ["threads=1", f"out={tmp_path / 'run'}"]), echo=lambda *_: None)
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_threads_auto_follows_the_affinity_mask(monkeypatch):
    from rgbdpose.experiment import environment

    monkeypatch.setattr(environment.os, "sched_getaffinity", lambda pid: {0, 3, 5}, raising=False)
    assert environment.resolve_threads("auto") == 3
    assert environment.resolve_threads("auto", local_world=2) == 1  # shared among torchrun's processes
    monkeypatch.delattr(environment.os, "sched_getaffinity")
    monkeypatch.setattr(environment.os, "cpu_count", lambda: 6)
    assert environment.resolve_threads("auto") == 6
    assert environment.machine_info("abc", torch.device("cpu"), 1, 4)["threads"] == 4


def test_baselines_in_the_same_table(cache_dir, tmp_path):
    out = tmp_path / "base"
    cfg = _cfg(cache_dir, out, ["methods=[mkl-f,nn-pose,nn-pose-gb,cnn-rgbd]", "cnn.steps=30", "cnn.lr_grid=[0.003,0.001]", "cnn.input_size=32"])
    run_training(cfg, echo=lambda *_: None)
    m, _ = _methods(out / "metrics.json")
    assert {"MKL-F", "NN-pose", "NN-pose-GB", "CNN-RGBD"} <= set(m)
    ckpt = torch.load(out / "models" / "coffee_mug.pt", weights_only=True)
    assert ckpt["methods"]["cnn-rgbd"]["meta"]["lr"] in (0.003, 0.001)
    run_evaluation(out, load_config(out / "config.yaml"), echo=lambda *_: None)
    m2, _ = _methods(out / "eval" / "videos-2" / "metrics.json")
    assert m2["CNN-RGBD"]["mean"] == pytest.approx(m["CNN-RGBD"]["mean"], abs=1e-6)
    assert m2["NN-pose"] == m["NN-pose"]


def test_turntable_rgb_degradation_reaches_the_renderer(monkeypatch, tmp_path):
    import rgbdpose.experiment.inputs as inputs
    from rgbdpose.experiment.environment import Timer

    seen = []
    monkeypatch.setattr(inputs, "ensure_turntable", lambda cache, settings, progress: seen.append(settings) or tmp_path)
    timer = Timer()
    for value in ("none", "kinect"):
        cfg = load_config(None, [f"data.turntable.rgb_degradation={value}", f"data.cache_dir={tmp_path}"])
        inputs.resolve_data_root(cfg, timer, False)
    assert [s.rgb_degradation for s in seen] == ["none", "kinect"]
    assert seen[0].key() == "b5211c64ba96"  # the clean set of dataset version 2 (tests/test_data_window.py)
    assert seen[1].key() != seen[0].key()


def test_cache_keys_change_only_for_sift_and_the_approximate_search(tmp_path):
    """The merge of faiss and SIFT (and the rename of embedding.alpha) keeps every older feature and exact-search embedding key:
    the new settings join a key only when they change what is cached."""
    from rgbdpose.cache import cache_key
    from rgbdpose.experiment.fitting import cache_settings
    from rgbdpose.experiment.inputs import feature_key_settings

    # The fields of FeatureSettings before features.local / sift_patch existed (main at 85566ce).
    old_fields = {"batch_size", "dhog_block_norm", "dhog_cells", "dhog_orientations", "gb_alpha", "gb_beta",
                  "gb_reference_size", "min_distance", "n_keypoints"}
    gb = feature_key_settings(_cfg(tmp_path, tmp_path / "o").features)
    assert set(gb) == old_fields
    assert feature_key_settings(_cfg(tmp_path, tmp_path / "o", ["features.sift_patch=24"]).features) == gb
    sift = feature_key_settings(_cfg(tmp_path, tmp_path / "o", ["features.local=sift"]).features)
    assert sift == {**gb, "local": "sift", "sift_patch": 40}

    exact = _cfg(tmp_path, tmp_path / "o").embedding.to_dict()
    assert exact["knn"] == "exact" and "knn_backend" not in cache_settings(exact)
    # keyed by the names the caches were made with
    old_names = {"spatial_weight": "alpha", "spatial_bandwidth": "sigma_x", "feature_bandwidth": "sigma_f"}
    assert cache_settings(exact) == {old_names.get(k, k): v for k, v in exact.items()
                                      if not (k == "dhog_pose_prior" and v is None)
                                      and not (k == "solver_precision" and v == "double")}
    # the eigensolver's precision joins the key only when it is not the double precision of older caches
    single = {**exact, "solver_precision": "single"}
    assert cache_settings(single) == {**cache_settings(exact), "solver_precision": "single"}
    approx = {**exact, "knn": "approx"}
    assert cache_settings(approx) == {**cache_settings(exact), "knn": "approx", "knn_backend": "faiss-hnsw"}
    assert cache_key(cache_settings(approx)) != cache_key({**cache_settings(exact), "knn": "approx"})
