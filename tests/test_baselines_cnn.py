"""Tests of the CNN-RGBD baseline (rgbdpose.baselines.cnn)."""

import io
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from rgbdpose.baselines import CNNSettings, PoseCNN, RGBDAugmentation, from_state, lr_sweep, predict_cnn
from rgbdpose.baselines import prepare_rgbd, to_state, train_cnn
from rgbdpose.baselines.cnn import training as cnn_training
from rgbdpose.evaluation.metrics import angular_error


def _rotate(img: torch.Tensor, deg: torch.Tensor) -> torch.Tensor:
    """Rotate (1, C, H, W) by each angle in deg (N,) about the centre, bilinear (grid_sample)."""
    th = torch.deg2rad(deg.double()).float()
    c, s = th.cos(), th.sin()
    z = torch.zeros_like(c)
    # The affine grid maps output to input coordinates, so this is a rotation by θ.
    A = torch.stack([torch.stack([c, -s, z], 1), torch.stack([s, c, z], 1)], 1)
    grid = F.affine_grid(A, (deg.shape[0], *img.shape[1:]), align_corners=False)
    return F.grid_sample(img.expand(deg.shape[0], -1, -1, -1), grid, align_corners=False, padding_mode="zeros")


def _toy(n: int, seed: int, size: int = 32):
    """Rotated copies of one random texture, as prepare_rgbd input; target = the rotation angle."""
    g = torch.Generator().manual_seed(1234)  # the texture is the same for every split
    low = torch.rand(1, 3, 6, 6, generator=g)
    tex = F.interpolate(low, size=(size, size), mode="bicubic", align_corners=False).clamp(0, 1)
    bump = F.interpolate(torch.rand(1, 1, 5, 5, generator=g), size=(size, size), mode="bicubic", align_corners=False)
    gp = torch.Generator().manual_seed(seed)
    deg = torch.rand(n, generator=gp) * 360.0
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, size), torch.linspace(-1, 1, size), indexing="ij")
    disk = (xx**2 + yy**2 <= 0.95**2)[None, None]
    rgb = _rotate(tex, deg) * disk
    depth = (0.8 + 0.05 * _rotate(bump, deg)) * disk
    mask = disk.expand(n, 1, size, size)
    return prepare_rgbd(rgb, depth, mask, size=size), deg.double().numpy()


# ----------------------------------------------------------------------------- prepare_rgbd


def test_prepare_shapes_channels_and_depth_normalisation():
    b, h = 2, 40
    rgb = torch.rand(b, 3, h, h)
    depth = torch.full((b, 1, h, h), 0.9)
    mask = torch.zeros(b, 1, h, h, dtype=torch.bool)
    mask[:, :, 10:30, 5:25] = True
    depth[:, :, 10:30, 5:25] = 0.7  # the object, nearer than the background
    depth[1, :, 10:25, 5:25] = 0.75  # image 1: 3/4 of the object at 0.75, so its median is 0.75
    depth[:, :, :3] = 0.0  # a band of holes at the top
    out = prepare_rgbd(rgb, depth, mask, size=h)
    assert out.shape == (b, 6, h, h) and out.dtype == torch.float32
    # Same size, no resampling: the planes are exact.
    torch.testing.assert_close(out[:, :3], rgb)
    for i in range(b):
        med = float(np.median(depth[i, 0][mask[i, 0]].numpy()))  # numpy reference
        ref = np.where(depth[i, 0] > 0, (depth[i, 0].numpy() - med) / 0.1, 0.0)
        np.testing.assert_allclose(out[i, 3].numpy(), ref, atol=1e-5)
    assert float(np.median(depth[1, 0][mask[1, 0]].numpy())) == pytest.approx(0.75)
    assert torch.equal(out[:, 4], (depth[:, 0] == 0).float())
    assert torch.equal(out[:, 5], mask[:, 0].float())
    # Far background is clipped at depth_clip units.
    far = prepare_rgbd(rgb, torch.where(mask, depth, torch.full_like(depth, 5.0)), mask, size=h)
    assert far[0, 3, 35, 2].item() == pytest.approx(5.0)


def test_prepare_resize_keeps_holes_out_of_depth():
    torch.manual_seed(0)
    rgb = torch.rand(1, 3, 64, 48)
    depth = torch.full((1, 1, 64, 48), 1.0)
    depth[..., ::2, :] = 0.0  # every other row missing: a naive resize would blend in zeros
    out = prepare_rgbd(rgb, depth, None, size=32, with_mask=False)
    assert out.shape == (1, 5, 32, 32)
    d, hole = out[0, 3], out[0, 4]
    # Wherever depth is marked valid it must equal the true normalised depth (0): no blending.
    assert torch.allclose(d[hole == 0], torch.zeros(()), atol=1e-5)
    assert (hole == 0).any()
    # Aspect padding: the 8 padded columns each side (at 64->32 scale: 4) are holes and background.
    assert torch.equal(out[0, 4, :, :3], torch.ones(32, 3))
    assert torch.equal(out[0, :3, :, :3], torch.zeros(3, 32, 3))


def test_prepare_all_missing_depth_gives_no_nan():
    rgb = torch.rand(3, 3, 20, 20)
    depth = torch.zeros(3, 1, 20, 20)
    depth[1] = float("nan")  # NaN depth counts as missing too
    mask = torch.ones(3, 1, 20, 20, dtype=torch.bool)
    out = prepare_rgbd(rgb, depth, mask, size=16)
    assert torch.isfinite(out).all()
    assert torch.equal(out[:, 3], torch.zeros(3, 16, 16))
    assert torch.equal(out[:, 4], torch.ones(3, 16, 16))


def test_prepare_mask_without_valid_depth_falls_back_to_valid_region():
    depth = torch.full((1, 1, 8, 8), 2.0)
    depth[..., :4, :] = 1.0
    mask = torch.zeros(1, 1, 8, 8, dtype=torch.bool)
    mask[..., 0, 0] = True
    depth[..., 0, 0] = 0.0  # the only mask pixel is a hole
    out = prepare_rgbd(torch.rand(1, 3, 8, 8), depth, mask, size=8)
    med = float(torch.median(depth[depth > 0]))
    torch.testing.assert_close(out[0, 3, 7, 7], torch.tensor((2.0 - med) / 0.1))


@pytest.mark.parametrize(
    "args, exc, msg",
    [
        ((torch.rand(2, 4, 8, 8), torch.ones(2, 1, 8, 8), None), ValueError, r"rgb of shape \(B, 3, H, W\)"),
        ((torch.rand(2, 3, 8, 8), torch.ones(2, 2, 8, 8), None), ValueError, r"depth of shape \(B, 1, H, W\)"),
        ((torch.rand(2, 3, 8, 8), torch.ones(1, 1, 8, 8), None), ValueError, r"expected depth of shape \(2, 1, 8, 8\)"),
        ((torch.rand(2, 3, 8, 8), torch.ones(2, 1, 8, 8), torch.ones(2, 1, 8, 8)), TypeError, "bool mask"),
        ((np.zeros((2, 3, 8, 8)), torch.ones(2, 1, 8, 8), None), TypeError, "torch.Tensor"),
    ],
)
def test_prepare_bad_input(args, exc, msg):
    with pytest.raises(exc, match=msg):
        prepare_rgbd(*args, size=8)


# ----------------------------------------------------------------------------- PoseCNN


def test_posecnn_shapes_and_unit_norm():
    torch.manual_seed(0)
    m = PoseCNN(6, width=8).eval()
    out = m(torch.rand(4, 6, 32, 32))
    assert out.shape == (4, 2)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(4))
    with pytest.raises(ValueError, match=r"expected x of shape \(B, 6, H, W\), got \(2, 5, 32, 32\)"):
        m(torch.rand(2, 5, 32, 32))
    with pytest.raises(ValueError, match="width"):
        PoseCNN(6, width=0)


# ----------------------------------------------------------------------------- training


def test_cnn_learns_rotated_texture_well_below_chance():
    x, deg = _toy(192, seed=0)
    xt, degt = _toy(64, seed=1)  # unseen angles
    settings = CNNSettings(steps=300, batch_size=32, lr=3e-3, width=16, seed=0, max_shift=2)
    model, hist = train_cnn(x, deg, settings, num_threads=1)
    err = angular_error(predict_cnn(model, xt), degt)
    assert err.mean() < 30.0, f"mean angular error {err.mean():.1f} deg (chance = 90)"
    assert np.mean(hist["loss"][-20:]) < np.mean(hist["loss"][:20])
    assert set(hist) == {"loss", "lr"} and len(hist["loss"]) == len(hist["lr"]) == 300
    # Cosine schedule after warm-up: peak lr then decays towards 0.
    assert max(hist["lr"]) == pytest.approx(3e-3) and hist["lr"][-1] < 1e-4


def test_train_is_deterministic_for_a_seed_and_leaves_global_rng_alone():
    x, deg = _toy(48, seed=0, size=24)
    torch.manual_seed(7)
    before = torch.get_rng_state()
    threads = torch.get_num_threads()
    s = CNNSettings(steps=15, batch_size=16, width=8, seed=3)
    m1, h1 = train_cnn(x, deg, s, num_threads=1)
    assert torch.equal(torch.get_rng_state(), before)
    assert torch.get_num_threads() == threads
    m2, h2 = train_cnn(x, deg, s, num_threads=1)
    m3, _ = train_cnn(x, deg, s.replace(seed=4), num_threads=1)
    p1, p2, p3 = predict_cnn(m1, x), predict_cnn(m2, x), predict_cnn(m3, x)
    assert h1["loss"] == h2["loss"]
    np.testing.assert_array_equal(p1, p2)
    assert not np.array_equal(p1, p3)


def _yaw_batch(deg, size=32):
    """prepare_rgbd-layout crops whose yaw is drawn in the RGB: a bright spot at angle θ on the object."""
    n = len(deg)
    yy, xx = torch.meshgrid(torch.arange(size).float(), torch.arange(size).float(), indexing="ij")
    c = (size - 1) / 2
    th = torch.deg2rad(torch.as_tensor(deg, dtype=torch.float32))
    sx, sy = c + 6 * th.cos(), c + 6 * th.sin()
    spot = torch.exp(-((xx - sx[:, None, None]) ** 2 + (yy - sy[:, None, None]) ** 2) / 8.0)
    disk = ((xx - c) ** 2 + (yy - c) ** 2 <= 10.5**2).float().expand(n, size, size)
    rgb = (0.3 + 0.5 * spot)[:, None].expand(n, 3, size, size) * disk[:, None]
    depth = torch.zeros(n, 1, size, size)
    hole = (1 - disk)[:, None]
    return torch.cat([rgb, depth, hole, disk[:, None]], dim=1)


def _yaw_readout(x):
    """Direction (deg) from the mask centroid to the RGB-weighted centroid inside the mask.

    Invariant under a translation that keeps the object in the crop, a brightness gain and a
    contrast change about any mean (which add a constant over the mask); a mirror image sends
    it to 180 − θ and a roll by φ to θ + φ.
    """
    b, _, h, w = x.shape
    yy, xx = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    m = x[:, 5]
    i = x[:, :3].mean(1) * m
    cx, cy = (m * xx).sum((1, 2)) / m.sum((1, 2)), (m * yy).sum((1, 2)) / m.sum((1, 2))
    vx = (i * (xx - cx[:, None, None])).sum((1, 2))
    vy = (i * (yy - cy[:, None, None])).sum((1, 2))
    return torch.rad2deg(torch.atan2(vy, vx)).remainder(360.0)


def test_augmentation_leaves_the_pose_label_unchanged():
    import kornia.augmentation as KA

    deg = torch.arange(0.0, 360.0, 15.0)
    x = _yaw_batch(deg)
    torch.testing.assert_close(_yaw_readout(x), deg, atol=0.5, rtol=0)  # the readout reads the label
    aug = RGBDAugmentation((32, 32), 6, max_shift=4, erase_p=1.0)
    for seed in range(5):
        torch.manual_seed(seed)
        y = aug(x)
        d = (_yaw_readout(y) - deg + 180.0).remainder(360.0) - 180.0
        assert d.abs().max() < 0.5, d
    # The readout does see what the augmentation must not do: a mirror and a roll move it.
    flipped = (_yaw_readout(x.flip(-1)) - (180.0 - deg) + 180.0).remainder(360.0) - 180.0
    assert flipped.abs().max() < 0.5
    assert ((_yaw_readout(x.flip(-1)) - deg + 180.0).remainder(360.0) - 180.0).abs().max() > 90
    rolled = _yaw_readout(x.transpose(-1, -2).flip(-1))  # a 90° roll
    assert ((rolled - deg + 180.0).remainder(360.0) - 180.0).abs().min() > 80
    # No op of the pipeline can flip or rotate.
    geometric = (KA.RandomHorizontalFlip, KA.RandomVerticalFlip, KA.RandomRotation, KA.RandomAffine,
                 KA.RandomPerspective, KA.RandomResizedCrop)
    assert not any(isinstance(m, geometric) for m in aug.modules())


def test_augmentation_shift_is_an_integer_translation_of_every_plane():
    torch.manual_seed(0)
    x = torch.rand(6, 6, 20, 24)
    aug = RGBDAugmentation((20, 24), 6, max_shift=3)
    torch.manual_seed(1)
    y = aug(x)
    # Kornia's transform of every sample is a pure translation: no flip, no rotation, no scale.
    t = aug.shift.transform_matrix
    torch.testing.assert_close(t[:, :2, :2], torch.eye(2).expand(6, 2, 2))
    # The mask plane (only the shift touches it) is the replicate-padded input, sliced at the
    # drawn offset, which is at most 3 px each way.
    xp = F.pad(x, (3, 3, 3, 3), mode="replicate")
    offsets = aug.shift._params["src"][:, 0].long()  # (B, 2) top-left corner (x, y)
    assert (offsets >= 0).all() and (offsets <= 6).all()
    assert len({tuple(o) for o in offsets.tolist()}) > 1  # samples get their own shifts
    for i, (ox, oy) in enumerate(offsets.tolist()):
        assert torch.equal(y[i, 5], xp[i, 5, oy : oy + 20, ox : ox + 24])
    # Without a shift the mask plane is untouched.
    assert torch.equal(RGBDAugmentation((20, 24), 6, max_shift=0)(x)[:, 5], x[:, 5])


def test_augmentation_colour_jitter_does_what_it_says():
    g = torch.Generator().manual_seed(0)
    x = torch.cat([0.2 + 0.5 * torch.rand(16, 3, 16, 16, generator=g), torch.zeros(16, 1, 16, 16),
                   torch.zeros(16, 1, 16, 16), torch.ones(16, 1, 16, 16)], dim=1)
    torch.manual_seed(0)
    y = RGBDAugmentation((16, 16), 6, max_shift=0, brightness=0.1, contrast=0.0, depth_noise=0.0, erase_p=0.0)(x)
    gain = y[:, :3] / x[:, :3]  # brightness: one gain per image, within [0.9, 1.1]
    torch.testing.assert_close(gain, gain[:, :1, :1, :1].expand_as(gain))
    assert ((gain >= 0.9 - 1e-6) & (gain <= 1.1 + 1e-6)).all() and gain.std() > 0.01
    torch.manual_seed(0)
    y = RGBDAugmentation((16, 16), 6, max_shift=0, brightness=0.0, contrast=0.2, depth_noise=0.0, erase_p=0.0)(x)
    # contrast about the grey mean (BT.601, as kornia's rgb_to_grayscale): y − m = c (x − m)
    w = torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)
    mean = (x[:, :3] * w).sum(1, keepdim=True).mean((2, 3), keepdim=True)
    c = (y[:, :3] - mean) / (x[:, :3] - mean)
    c_img = c.flatten(1).median(1).values
    torch.testing.assert_close(y[:, :3], (mean + c_img.view(-1, 1, 1, 1) * (x[:, :3] - mean)).clamp(0, 1),
                               atol=1e-5, rtol=0)
    assert ((c_img >= 0.8 - 1e-5) & (c_img <= 1.2 + 1e-5)).all() and c_img.std() > 0.02
    assert torch.equal(y[:, 3:], x[:, 3:])  # depth, hole and mask planes untouched


def test_augmentation_depth_noise_and_holes_do_what_they_say():
    x, _ = _toy(32, seed=0, size=32)
    torch.manual_seed(0)
    y = RGBDAugmentation((32, 32), 6, max_shift=0, depth_noise=0.1, erase_p=0.0)(x)
    hole = x[:, 4] == 1
    assert torch.equal(y[:, 4], x[:, 4]) and torch.equal(y[:, 3][hole], torch.zeros(int(hole.sum())))
    noise = (y[:, 3] - x[:, 3])[~hole]
    assert abs(noise.std().item() - 0.1) < 0.005 and abs(noise.mean().item()) < 0.005
    torch.manual_seed(0)
    y = RGBDAugmentation((32, 32), 6, max_shift=0, depth_noise=0.0, erase_p=1.0, erase_scale=(0.05, 0.2))(x)
    new = (y[:, 4] == 1) & ~hole
    for i in range(x.shape[0]):
        rows, cols = new[i].nonzero(as_tuple=True)
        assert rows.numel() > 0  # every sample got a hole (erase_p = 1)
        box = torch.zeros_like(new[i])
        box[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1] = True
        assert torch.equal(new[i], box & ~hole[i])  # one rectangle (less the old holes)
        area = box.float().mean().item()
        assert 0.05 - 0.02 <= area <= 0.2 + 0.02
    assert set(y[:, 4].unique().tolist()) <= {0.0, 1.0}
    assert torch.equal(y[:, 3][y[:, 4] == 1], torch.zeros(int((y[:, 4] == 1).sum())))  # holes carry no depth
    keep = y[:, 4] == 0
    assert torch.equal(y[:, 3][keep], x[:, 3][keep])  # elsewhere depth is as it was


def test_augmentation_is_seeded_and_checks_its_input():
    x, _ = _toy(8, seed=0, size=24)
    aug = RGBDAugmentation((24, 24), 6)
    torch.manual_seed(3)
    a = aug(x)
    torch.manual_seed(3)
    assert torch.equal(a, aug(x))
    with pytest.raises(ValueError, match=r"expected x of shape \(B, 6, 24, 24\), got \(8, 6, 20, 24\)"):
        aug(x[..., :20, :])
    with pytest.raises(ValueError, match="max_shift"):
        RGBDAugmentation((24, 24), max_shift=-1)
    # Other layouts get the shift only.
    z = torch.rand(2, 4, 24, 24)
    torch.manual_seed(0)
    out = RGBDAugmentation((24, 24), 4, max_shift=0)(z)
    assert torch.equal(out, z)


def test_predict_range_and_known_answer():
    torch.manual_seed(0)
    m = PoseCNN(6, width=8).eval()
    # Force the head's output to a known vector: zero weights, bias (cos, sin) of 135 deg.
    last = m.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor([math.cos(math.radians(135.0)), math.sin(math.radians(135.0))]))
    p = predict_cnn(m, torch.rand(5, 6, 16, 16), batch_size=2)
    assert p.shape == (5,) and p.dtype == np.float64
    np.testing.assert_allclose(p, 135.0, atol=1e-4)
    with torch.no_grad():
        last.bias.copy_(torch.tensor([1.0, -1e-9]))
    p = predict_cnn(m, torch.rand(3, 6, 16, 16))
    assert ((p >= 0) & (p < 360)).all()


def test_bad_training_input():
    x = torch.rand(10, 6, 16, 16)
    one = CNNSettings(steps=1)
    with pytest.raises(ValueError, match=r"poses_deg of shape \(10,\)"):
        train_cnn(x, np.zeros(9), one)
    with pytest.raises(ValueError, match=r"\(N, C, H, W\)"):
        train_cnn(torch.rand(10, 16, 16), np.zeros(10), one)
    with pytest.raises(ValueError, match="cnn.lr must be > 0"):
        CNNSettings(lr=0.0)
    with pytest.raises(ValueError, match="steps"):
        one.replace(steps=0)
    with pytest.raises(ValueError, match=r"cnn.warmup must be in \[0, 1\)"):
        CNNSettings(warmup=1.0)
    with pytest.raises(TypeError, match="CNNSettings"):
        train_cnn(x, np.zeros(10), {"steps": 1})
    m = PoseCNN(6, width=8)
    with pytest.raises(ValueError, match=r"expected x of shape \(N, 6, H, W\), got \(2, 5, 16, 16\)"):
        predict_cnn(m, torch.rand(2, 5, 16, 16))
    with pytest.raises(TypeError, match="PoseCNN"):
        predict_cnn(torch.nn.Linear(2, 2), x)


# ----------------------------------------------------------------------------- state


def test_state_round_trip_identical_predictions():
    x, deg = _toy(32, seed=0, size=24)
    m, _ = train_cnn(x, deg, CNNSettings(steps=5, batch_size=8, width=8), num_threads=1)
    buf = io.BytesIO()
    torch.save(to_state(m, meta={"size": 24, "lr": 1e-3}), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    m2 = from_state(state)
    assert state["meta"] == {"size": 24, "lr": 1e-3}
    np.testing.assert_array_equal(predict_cnn(m, x), predict_cnn(m2, x))
    bad = dict(state)
    bad["state_dict"] = {k: v for k, v in state["state_dict"].items() if "head" not in k}
    with pytest.raises(RuntimeError, match="Missing key"):
        from_state(bad)
    with pytest.raises(ValueError, match="PoseCNN/1"):
        from_state({"config": {}})
    # a checkpoint written before the unused category embedding was removed still loads
    old = {**state, "config": {**state["config"], "n_categories": 0, "embed_dim": 16}}
    np.testing.assert_array_equal(predict_cnn(from_state(old), x), predict_cnn(m, x))


# ----------------------------------------------------------------------------- lr sweep


def test_lr_sweep_holds_groups_out(monkeypatch):
    x, deg = _toy(40, seed=0, size=24)
    groups = np.where(np.arange(40) < 24, 1, 4)  # two "training videos" of unequal size
    x[:, 0, 0, 0] = torch.from_numpy(groups).float()  # tag each crop with its group
    seen = []
    real = cnn_training.train_cnn

    def spy(xtr, ptr, settings, **kw):
        seen.append((sorted(set(xtr[:, 0, 0, 0].tolist())), xtr.shape[0], settings.lr))
        return real(xtr, ptr, settings, **kw)

    monkeypatch.setattr(cnn_training, "train_cnn", spy)
    settings = CNNSettings(steps=3, batch_size=8, width=8, augment=False)
    best, scores = lr_sweep(x, deg, groups, lr_grid=(1e-2, 1e-3), settings=settings, num_threads=1)
    # Each lr trains once per held-out group, on the other group only.
    assert seen == [([4.0], 16, 1e-2), ([1.0], 24, 1e-2), ([4.0], 16, 1e-3), ([1.0], 24, 1e-3)]
    assert set(scores) == {1e-2, 1e-3} and best in scores
    assert best == max(scores, key=scores.get)
    assert all(0.0 <= s <= 100.0 for s in scores.values())


def test_lr_sweep_bad_input():
    x = torch.rand(6, 6, 16, 16)
    with pytest.raises(ValueError, match="at least two groups"):
        lr_sweep(x, np.zeros(6), np.ones(6, dtype=int))
    with pytest.raises(ValueError, match=r"groups of shape \(6,\)"):
        lr_sweep(x, np.zeros(6), np.ones(5, dtype=int))
    with pytest.raises(ValueError, match="lr_grid"):
        lr_sweep(x, np.zeros(6), np.array([0, 0, 0, 1, 1, 1]), lr_grid=())


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_train_and_predict():
    x, deg = _toy(32, seed=0, size=24)
    m, _ = train_cnn(x, deg, CNNSettings(steps=5, batch_size=8, width=8), device="cuda")
    assert next(m.parameters()).is_cuda
    p = predict_cnn(m, x.cuda())
    assert p.shape == (32,) and ((p >= 0) & (p < 360)).all()
    # The checkpoint moves to CPU and predicts the same to float tolerance.
    np.testing.assert_allclose(predict_cnn(from_state(to_state(m)), x), p, atol=1e-3)
