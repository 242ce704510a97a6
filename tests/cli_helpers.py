"""Helpers of the command-line tests (test_cli.py, test_sweep.py): the small run's overrides and the
check that a command failed with one readable error line."""

#: Overrides that make a train.py run on the tiny turntable set take seconds.
SMALL = [
    "embedding.gb_dim=8", "embedding.dhog_dim=4", "embedding.n_neighbors=5", "regression.learned.steps=10",
    "report.figures=false", "report.tensorboard=false", "methods=[dhog,gsgb]", "progress=false",
    "features.n_keypoints=20", "embedding.solver=eigh", "report.weight_sweep_points=0", "report.projector=false",
]


def assert_user_error(p, *needles, code=2):
    err = p.stderr
    assert p.returncode == code, (p.returncode, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1, err[-2000:]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]
