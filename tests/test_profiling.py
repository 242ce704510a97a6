"""Tests of the named stage ranges (rgbdpose.profiling)."""

import json
import time

import torch

from rgbdpose.embedding.graph import local_feature_graph
from rgbdpose.profiling import STAGES, StageClock, profile_trace, stage


def test_a_listening_clock_times_each_range_under_its_name():
    with StageClock() as clock:
        with stage("a"):
            time.sleep(0.05)
        with stage("a"):
            pass
        with stage("b"):
            with stage("c"):
                time.sleep(0.02)
    assert set(clock.seconds) == {"a", "b", "c"}
    assert clock.calls == {"a": 2, "b": 1, "c": 1}
    assert 0.05 <= clock.seconds["a"] < 5.0
    assert clock.seconds["b"] >= clock.seconds["c"] >= 0.02  # an outer range holds its inner ones


def test_no_clock_no_record_and_a_name_inside_itself_counts_once():
    clock = StageClock()
    with stage("a"):
        pass
    assert not clock.seconds  # not listening
    with clock:
        with stage("outer"):
            with stage("outer"):  # e.g. a fallback that calls its own stage again
                time.sleep(0.01)
    assert clock.calls == {"outer": 1}


def test_clock_call_opens_a_range_and_listens_inside_it_only_filters():
    clock = StageClock()
    with clock("fit"):
        with stage("ridge_solve"):
            pass
    with stage("ridge_solve"):  # outside: not heard
        pass
    assert clock.calls == {"fit": 1, "ridge_solve": 1}
    picky = StageClock(only={"graph"})
    with picky:
        with stage("graph"):
            with stage("knn"):
                pass
    assert dict(picky.calls) == {"graph": 1}
    # Two clocks hear the same range.
    a, b = StageClock(), StageClock()
    with a, b:
        with stage("x"):
            pass
    assert a.calls["x"] == b.calls["x"] == 1


def _spin(seconds):
    import time

    t0 = time.process_time()
    while time.process_time() - t0 < seconds:
        pass


def _spin_child():  # a module-level target, so any start method can pickle it
    _spin(0.3)


def test_cpu_seconds_count_work_not_waiting_and_waited_children():
    import multiprocessing as mp
    import time

    clock = StageClock()
    with clock:
        with stage("busy"):
            _spin(0.2)
        with stage("sleep"):
            time.sleep(0.2)
        with stage("child"):
            p = mp.get_context("spawn").Process(target=_spin_child)
            p.start()
            p.join()
    assert clock.cpu_seconds["busy"] >= 0.2 and clock.cpu_seconds["busy"] <= clock.seconds["busy"] + 0.05
    assert clock.seconds["sleep"] >= 0.2 and clock.cpu_seconds["sleep"] < 0.05
    # the child's own 0.3 s of CPU is in the range that waited for it; the parent mostly waited
    assert clock.cpu_seconds["child"] >= 0.3


def test_hooks_see_every_recorded_range():
    seen = []

    class Spy(StageClock):
        def on_enter(self, name):
            seen.append(("enter", name))

        def on_exit(self, name, seconds):
            seen.append(("exit", name, seconds >= 0))

    with Spy():
        with stage("a"):
            with stage("b"):
                pass
    assert seen == [("enter", "a"), ("enter", "b"), ("exit", "b", True), ("exit", "a", True)]


def _tiny_graph_inputs():
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(6, 7, 5, generator=g, dtype=torch.float64)
    locs = torch.rand(6, 7, 2, generator=g, dtype=torch.float64)
    return feats, locs, torch.ones(6, 7, dtype=torch.bool)


def test_package_stages_open_their_ranges():
    feats, locs, valid = _tiny_graph_inputs()
    with StageClock() as clock:
        local_feature_graph(feats, locs, valid, sigma_x=0.3, n_neighbors=4)
    assert {"graph", "knn"} <= set(clock.seconds) and set(clock.seconds) <= set(STAGES)
    # an embedding that searches once for its folds too: the search is still inside the graph's range
    from rgbdpose.embedding.estimators import LocalFeatureEmbedding

    with StageClock() as clock:
        LocalFeatureEmbedding(n_components=3, n_neighbors=4, solver="eigh").fit(
            feats, locs, valid, blocks=torch.tensor([0, 0, 0, 1, 1, 1]))
    assert clock.calls["graph"] == 1 and clock.calls["knn"] == 1 and clock.seconds["graph"] >= clock.seconds["knn"]


def test_ranges_appear_in_the_profiler_and_in_the_tensorboard_trace(tmp_path):
    feats, locs, valid = _tiny_graph_inputs()
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        local_feature_graph(feats, locs, valid, sigma_x=0.3, n_neighbors=4)
    names = {e.key for e in prof.key_averages()}
    assert {"graph", "knn"} <= names
    with profile_trace(tmp_path / "trace"):
        with stage("my_stage"):
            local_feature_graph(feats, locs, valid, sigma_x=0.3, n_neighbors=4)
    files = list((tmp_path / "trace").glob("*.pt.trace.json"))
    assert len(files) == 1  # the file name TensorBoard's profiler plugin looks for
    events = json.loads(files[0].read_text())["traceEvents"]
    spans = {e["name"] for e in events if e.get("cat") == "user_annotation"}
    assert {"my_stage", "graph", "knn"} <= spans


def test_profile_trace_none_profiles_nothing():
    with profile_trace(None):
        with stage("x"):
            pass
    assert not torch.autograd.profiler._is_profiler_enabled
