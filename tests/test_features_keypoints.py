"""Tests for rgbdpose.features.keypoints.select_keypoints."""

import pytest
import torch

from rgbdpose.features import oriented_edges, select_keypoints


def _brute_force_greedy(score, k, min_distance):
    """Reference greedy NMS on one (H, W) score map, plain Python."""
    h, w = score.shape
    s = score.clone()
    out = []
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    for _ in range(k):
        v, i = s.reshape(-1).max(0)
        if v <= 0:
            break
        y, x = divmod(int(i), w)
        out.append((x, y))
        s[(xx - x) ** 2 + (yy - y) ** 2 < min_distance ** 2] = -1
    return out


def test_shapes_and_matches_reference_greedy():
    torch.manual_seed(0)
    img = torch.rand(3, 3, 40, 36, dtype=torch.float64)
    kp, ok = select_keypoints(img, k=20, min_distance=4)
    assert kp.shape == (3, 20, 2) and ok.shape == (3, 20) and kp.dtype == torch.float64
    score = oriented_edges(img).amax(1)
    for i in range(3):
        ref = _brute_force_greedy(score[i], 20, 4)
        got = [tuple(int(v) for v in p) for p in kp[i][ok[i]]]
        assert got == ref


def test_min_distance_is_guaranteed_and_mask_respected():
    torch.manual_seed(1)
    img = torch.rand(2, 1, 48, 48)
    mask = torch.zeros(2, 1, 48, 48, dtype=torch.bool)
    mask[0, :, 10:40, 5:30] = True
    mask[1, :, 20:30, 20:30] = True
    kp, ok = select_keypoints(img, mask=mask, k=45, min_distance=5, border=2)
    for i in range(2):
        p = kp[i][ok[i]]
        d = torch.cdist(p, p) + 1e3 * torch.eye(len(p))
        assert d.min() >= 5
        xi, yi = p[:, 0].long(), p[:, 1].long()
        assert mask[i, 0, yi, xi].all()
    # the small mask (10 x 10) cannot hold 45 points 5 px apart: padded rows invalid
    assert ok[0].sum() > ok[1].sum() and not ok[1].all()
    assert (kp[1][~ok[1]] == 0).all()
    # valid rows come first (strongest first)
    assert (ok[1].long().diff() <= 0).all()


def test_blank_image_has_no_valid_points_and_border():
    kp, ok = select_keypoints(torch.zeros(2, 3, 20, 20), k=5)
    assert not ok.any() and (kp == 0).all()
    torch.manual_seed(2)
    kp, ok = select_keypoints(torch.rand(1, 1, 30, 30), k=30, border=4)
    p = kp[0][ok[0]]
    assert ((p >= 4) & (p <= 25)).all()


def test_vertical_edge_points_on_edge():
    img = torch.zeros(1, 1, 32, 32)
    img[..., 16:] = 1.0
    kp, ok = select_keypoints(img, k=10, min_distance=5)
    p = kp[0][ok[0]]
    assert set(p[:, 0].tolist()) <= {15.0, 16.0}
    assert len(p) == 7  # 32 rows / 5 px spacing, ties go to x = 15 first
    assert (p[:, 1].diff() >= 5).all()


def test_batch_equals_loop():
    torch.manual_seed(3)
    img = torch.rand(4, 3, 25, 31)
    kp, ok = select_keypoints(img, k=12)
    for i in range(4):
        k1, o1 = select_keypoints(img[i:i + 1], k=12)
        assert torch.equal(k1[0], kp[i]) and torch.equal(o1[0], ok[i])


def test_bad_inputs():
    img = torch.rand(1, 3, 20, 20)
    with pytest.raises(ValueError, match="positive int"):
        select_keypoints(img, k=0)
    with pytest.raises(ValueError, match=r"\(B, C, H, W\)"):
        select_keypoints(torch.rand(3, 20, 20))
    with pytest.raises(ValueError, match="1 \\(grey\\) or 3"):
        select_keypoints(torch.rand(1, 2, 20, 20))
    with pytest.raises(ValueError, match="mask of shape"):
        select_keypoints(img, mask=torch.ones(1, 1, 10, 10, dtype=torch.bool))
    with pytest.raises(ValueError, match="min_distance"):
        select_keypoints(img, min_distance=0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    torch.manual_seed(0)
    img = torch.rand(3, 3, 40, 40, dtype=torch.float64)  # float64: no near-ties
    kp, ok = select_keypoints(img)
    kc, oc = select_keypoints(img.cuda())
    assert torch.equal(oc.cpu(), ok)
    assert (kc.cpu() - kp).abs().max() == 0
