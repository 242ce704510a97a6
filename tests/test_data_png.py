"""The renderer's PNG writer: standard files whose decoded pixels are the arrays written."""

import io

import numpy as np
import pytest
from PIL import Image

from rgbdpose.data.layout import FrameRecord, load_frame
from rgbdpose.data.png import encode_png, write_png


def _arrays(seed=0):
    g = np.random.default_rng(seed)
    h, w = 37, 53  # odd sizes: rows of any length
    return {"rgb": g.integers(0, 256, (h, w, 3), dtype=np.uint8),
            "mask": (g.random((h, w)) > 0.5).astype(np.uint8) * 255,
            "depth": g.integers(0, 65536, (h, w), dtype=np.uint16)}


@pytest.mark.parametrize("kind", ["rgb", "mask", "depth"])
@pytest.mark.parametrize("level", [0, 1, 9])
def test_pillow_decodes_the_array_written(kind, level):
    arr = _arrays()[kind]
    im = Image.open(io.BytesIO(encode_png(arr, level)))
    im.load()  # the decoder checks the CRCs and the zlib stream
    assert im.format == "PNG" and im.size == (arr.shape[1], arr.shape[0])
    got = np.asarray(im)
    assert got.dtype == arr.dtype and np.array_equal(got, arr)
    # the same pixels as Pillow's own file of the array
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG", compress_level=1)
    assert np.array_equal(np.asarray(Image.open(buf)), got)


def test_the_dataset_reader_loads_a_frame_written_so_as_pillows(tmp_path):
    """A frame in the dataset's layout (crop, depthcrop, maskcrop, loc) reads back identically
    whichever writer made its PNGs."""
    a = _arrays(1)
    a["depth"] = (a["depth"] % 4000).astype(np.uint16)
    frames = {}
    for name, save in (("ours", lambda x, p: write_png(x, p)),
                       ("pillow", lambda x, p: Image.fromarray(x).save(p, format="PNG", compress_level=1))):
        d = tmp_path / name / "coffee_mug" / "coffee_mug_1"
        d.mkdir(parents=True)
        stem = d / "coffee_mug_1_2_1"
        save(a["rgb"], f"{stem}_crop.png")
        save(a["depth"], f"{stem}_depthcrop.png")
        save(a["mask"], f"{stem}_maskcrop.png")
        (d / "coffee_mug_1_2_1_loc.txt").write_text("100,200\n")
        frames[name] = load_frame(FrameRecord("coffee_mug", "coffee_mug_1", 2, 1, 0.0, (100, 200), str(stem), True))
    ours, theirs = frames["ours"], frames["pillow"]
    assert ours.keys() == theirs.keys()
    for k in ours:
        x, y = ours[k], theirs[k]
        assert np.array_equal(np.asarray(x), np.asarray(y)), k


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.float32), np.zeros((4, 4, 4), np.uint8),
                                 np.zeros((0, 4), np.uint8)])
def test_other_images_are_refused(bad):
    with pytest.raises(ValueError, match="expected"):
        encode_png(bad)


@pytest.mark.parametrize("level", [0, 1])
@pytest.mark.parametrize("kind", ["rgb", "mask", "depth"])
def test_the_fast_reader_gives_the_array_written(kind, level, tmp_path):
    from rgbdpose.data.png import read_plain_png

    arr = _arrays(2)[kind]
    write_png(arr, tmp_path / "a.png", level)
    got = read_plain_png(tmp_path / "a.png")
    assert got is not None and got.dtype == arr.dtype and np.array_equal(got, arr)


def test_the_fast_reader_leaves_filtered_and_broken_files_to_pillow(tmp_path):
    from rgbdpose.data.layout import DatasetError
    from rgbdpose.data.png import read_plain_png

    # a smooth gradient: Pillow's adaptive filters pick Sub/Up rows, which the fast path refuses
    ramp = np.add.outer(np.arange(40), np.arange(50)).astype(np.uint8)
    Image.fromarray(ramp).save(tmp_path / "pillow.png", format="PNG", compress_level=1)
    assert read_plain_png(tmp_path / "pillow.png") is None
    # a zlib stream cut inside its Adler-32 trailer (CRCs intact), and a file whose first row is plain but a later one
    # filtered: both refused
    import struct
    import zlib

    from rgbdpose.data import png as png_mod

    rows = np.zeros((6, 1 + 3 * 5), np.uint8)
    rows[:, 1:] = 7
    header = png_mod._chunk(b"IHDR", struct.pack(">IIBBBBB", 5, 6, 8, 2, 0, 0, 0))
    end = png_mod._chunk(b"IEND", b"")
    cut = png_mod._SIGNATURE + header + png_mod._chunk(b"IDAT", zlib.compress(rows.tobytes())[:-2]) + end
    (tmp_path / "cut.png").write_bytes(cut)
    assert read_plain_png(tmp_path / "cut.png") is None
    rows[4, 0] = 1  # row 4: filter Sub
    late = png_mod._SIGNATURE + header + png_mod._chunk(b"IDAT", zlib.compress(rows.tobytes())) + end
    (tmp_path / "late.png").write_bytes(late)
    assert read_plain_png(tmp_path / "late.png") is None
    rows[4, 0] = 0
    plain = png_mod._SIGNATURE + header + png_mod._chunk(b"IDAT", zlib.compress(rows.tobytes())) + end
    (tmp_path / "plain.png").write_bytes(plain)
    assert np.array_equal(read_plain_png(tmp_path / "plain.png"), np.full((6, 5, 3), 7, np.uint8))
    # one flipped byte in the zlib stream: the CRC check refuses it, and Pillow reports the file
    good = encode_png(_arrays(3)["rgb"])
    bad = bytearray(good)
    bad[60] ^= 0xFF
    d = tmp_path / "coffee_mug" / "coffee_mug_1"
    d.mkdir(parents=True)
    stem = d / "coffee_mug_1_2_1"
    (tmp_path / "bad.png").write_bytes(bytes(bad))
    assert read_plain_png(tmp_path / "bad.png") is None
    Path = type(tmp_path)
    Path(f"{stem}_crop.png").write_bytes(bytes(bad))
    write_png(np.full((37, 53), 900, np.uint16), f"{stem}_depthcrop.png")
    write_png(np.full((37, 53), 255, np.uint8), f"{stem}_maskcrop.png")
    rec = FrameRecord("coffee_mug", "coffee_mug_1", 2, 1, 0.0, (1, 1), str(stem), True)
    with pytest.raises(DatasetError, match="crop.png"):
        load_frame(rec)
    # a depth of another size than the crop: the fast path steps aside and the check names the file
    Path(f"{stem}_crop.png").write_bytes(good)
    write_png(np.full((30, 53), 900, np.uint16), f"{stem}_depthcrop.png")
    with pytest.raises(DatasetError, match="depthcrop.png: depth size"):
        load_frame(rec)
