"""The PIZ encoder (usdsprite.render.piz) against the OpenEXR package's own: every chunk and
every file byte for byte, the Huffman code against a slow reference of OpenEXR's, and the
frames read back by OpenImageIO."""

from __future__ import annotations

import struct

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest

from usdsprite.render import exr, piz


def _chunks(data: bytes) -> list[tuple[int, bytes]]:
    """``(y, bytes)`` of each chunk of a single-part scanline EXR, by its offset table."""
    items, end = exr._header_attributes(data)
    window = dict((n, v) for n, _, v in items)[b"dataWindow"]
    _, y0, _, y1 = struct.unpack("<4i", window)
    n = (y1 - y0) // piz.LINES + 1
    out = []
    for off in np.frombuffer(data, "<u8", n, end).tolist():
        y, size = struct.unpack("<ii", data[off:off + 8])
        out.append((y, data[off + 8:off + 8 + size]))
    return out


def _images():
    rng = np.random.default_rng(7)
    yy, xx = np.mgrid[0:77, 0:301]
    ramp = (xx * 77 + yy) / xx.size
    smooth = np.dstack([np.sin(xx / 40.0 + c) * 0.5 + 0.5 for c in range(4)])
    flat = np.zeros((77, 301, 4))
    flat[30:50, 100:] = 0.25  # runs longer than 255 values, and runs of a few
    return {
        "noise": rng.uniform(0, 1, (77, 301, 4)),  # many values: the 14-bit wavelet
        # 36,000 values in a chunk, more than 14 bits: the modulo 16-bit wavelet
        "wide": np.dstack([np.exp(-12 + 22 * ((ramp + c / 4) % 1)) * (-1) ** c for c in range(4)]),
        "smooth": smooth + rng.normal(0, 0.001, smooth.shape),
        "runs": flat,
        "grain": smooth + rng.normal(0, 0.05, smooth.shape),
    }


def _reference_file(tmp_path, px: np.ndarray, names: list[str], spec, header) -> bytes:
    path = tmp_path / "ref.exr"
    channels = {n: np.ascontiguousarray(px[..., i]) for i, n in enumerate(names)}
    OpenEXR.File(header, channels).write(str(path))
    return path.read_bytes()


@pytest.mark.parametrize("kind", list(_images()))
def test_every_chunk_and_the_whole_file_are_openexrs(tmp_path, kind):
    px = _images()[kind].astype(np.float16)
    names = ["R", "G", "B", "A"]
    spec = oiio.ImageSpec(301, 77, 4, oiio.HALF)
    spec.y = -5  # a data window off the origin: the chunks' y
    header = exr._openexr_header(spec, {"usdsprite:sourceFrame": 3}, "piz")
    ref = _reference_file(tmp_path, px, names, spec, header)
    assert exr._write_piz(tmp_path / "mine.exr", px, spec, header)
    mine = (tmp_path / "mine.exr").read_bytes()
    ref_chunks, mine_chunks = _chunks(ref), _chunks(mine)
    assert all(len(b) < 32 * 301 * 4 * 2 for _, b in ref_chunks[:-1])  # compressed, not raw
    assert [y for y, _ in mine_chunks] == [y for y, _ in ref_chunks] == list(range(-5, 72, 32))
    for (_, a), (_, b) in zip(ref_chunks, mine_chunks):
        assert a == b
    assert mine == ref
    back = oiio.ImageBuf(str(tmp_path / "mine.exr"))
    assert np.array_equal(back.get_pixels(oiio.HALF).view(np.uint16), px.view(np.uint16))


def test_an_incompressible_chunk_is_stored_raw_as_openexr_stores_it(tmp_path):
    rng = np.random.default_rng(3)
    px = rng.integers(0, 2 ** 16, (40, 64, 3), dtype=np.uint16).view(np.float16)
    px[~np.isfinite(px)] = 0
    spec = oiio.ImageSpec(64, 40, 3, oiio.HALF)
    header = exr._openexr_header(spec, {}, "piz")
    ref = _reference_file(tmp_path, px, ["R", "G", "B"], spec, header)
    assert exr._write_piz(tmp_path / "mine.exr", px, spec, header)
    mine = (tmp_path / "mine.exr").read_bytes()
    assert any(len(b) == 32 * 64 * 3 * 2 for _, b in _chunks(ref))  # the raw case is reached
    assert mine == ref


def test_channels_are_written_in_the_order_of_their_names(tmp_path):
    px = np.random.default_rng(5).uniform(0, 1, (33, 50, 3)).astype(np.float16)
    spec = oiio.ImageSpec(50, 33, 3, oiio.HALF)
    spec.channelnames = ("Z", "A", "b")
    header = exr._openexr_header(spec, {}, "piz")
    ref = _reference_file(tmp_path, px, ["Z", "A", "b"], spec, header)
    assert exr._write_piz(tmp_path / "mine.exr", px, spec, header)
    assert (tmp_path / "mine.exr").read_bytes() == ref


@pytest.mark.parametrize("seed", range(6))
def test_the_code_lengths_are_those_of_openexrs_heap(seed):
    rng = np.random.default_rng(seed)
    freq = np.zeros(piz.ENCSIZE, np.int64)
    used = rng.choice(65536, size=int(rng.integers(1, 3000)), replace=False)
    # few distinct frequencies: ties everywhere, between leaves and merged nodes
    freq[used] = rng.choice([1, 1, 2, 3, 5, 8, 5000, 40000], size=used.size)
    want, im, iM = piz.reference_code_lengths(freq)
    got = np.empty(piz.ENCSIZE, np.int64)
    assert piz.code_lengths(freq.copy(), got) == (im, iM)
    assert np.array_equal(got, want)
    # a prefix code: Kraft's sum is exactly 1
    lengths = got[got > 0]
    assert sum(2.0 ** -float(n) for n in lengths) == pytest.approx(1.0, abs=1e-12)


def _kernel_huffman(raw: np.ndarray) -> bytes:
    out = np.zeros(10 * raw.size + 65536, np.uint8)
    freq, lengths = np.empty(piz.ENCSIZE, np.int64), np.empty(piz.ENCSIZE, np.int64)
    end = piz.huffman(raw, out, 0, freq, lengths, np.empty(piz.ENCSIZE, np.uint64))
    return out[:end].tobytes()


@pytest.mark.parametrize("kind", ["runs", "grain"])
def test_the_huffman_reference_is_openexrs_coder(tmp_path, kind):
    # each chunk the package wrote is the bitmap, the coded length and the Huffman bytes of the
    # values mapped and transformed, which encode_chunk leaves in its buffer (its bytes are
    # the package's: the test above); "runs" has runs over 255 values, and of a few
    px = _images()[kind].astype(np.float16)
    spec = oiio.ImageSpec(301, 77, 4, oiio.HALF)
    ref = _reference_file(tmp_path, px, ["R", "G", "B", "A"], spec, exr._openexr_header(spec, {}, "piz"))
    values = px.view(np.uint16)
    for (y, chunk) in _chunks(ref):
        rows = values[y:y + piz.LINES]
        buf = np.ascontiguousarray(rows.transpose(2, 0, 1)[::-1]).ravel()  # A, B, G, R planes
        piz.encode_chunk(buf, 301, rows.shape[0], 4, np.empty(piz.scratch_bytes(301, 4), np.uint8),
                         np.empty(piz.ENCSIZE, np.int64), np.empty(piz.ENCSIZE, np.int64),
                         np.empty(piz.ENCSIZE, np.uint64))
        lo, hi = struct.unpack("<HH", chunk[:4])
        start = 4 + (hi - lo + 1 if lo <= hi else 0) + 4
        assert piz.reference_huffman(buf) == chunk[start:] == _kernel_huffman(buf)


def test_codes_longer_than_32_bits_are_written_as_openexr_writes_them():
    # counts of a Fibonacci sequence make the deepest Huffman tree there is: 35 symbols, the
    # rarest with 33- and 34-bit codes (the kernel's loop keeps codes of up to 32 bits in its
    # common case); each common symbol's values in runs, the rarest seven's single values put
    # among them at random, so that their codes fall at every place in a 32-bit word
    fib = [1, 1]
    while len(fib) < 35:
        fib.append(fib[-1] + fib[-2])
    symbols = np.arange(35, dtype=np.uint16) * 3
    rare = np.repeat(symbols[:7], fib[:7])
    raw = np.repeat(symbols[7:], fib[7:])
    rng = np.random.default_rng(5)
    raw = np.insert(raw, np.sort(rng.integers(0, raw.size, rare.size)), rng.permutation(rare))
    lengths, _, _ = piz.reference_code_lengths(np.bincount(raw, minlength=piz.ENCSIZE))
    assert lengths.max() > 32
    assert piz.reference_huffman(raw) == _kernel_huffman(raw)


def test_one_value_alone_makes_a_two_symbol_code():
    freq = np.zeros(piz.ENCSIZE, np.int64)
    freq[0] = 1000
    got = np.empty(piz.ENCSIZE, np.int64)
    assert piz.code_lengths(freq, got) == (0, 1)
    assert got[0] == got[1] == 1 and got.sum() == 2


def test_a_header_not_written_here_goes_to_the_openexr_package(tmp_path):
    spec = oiio.ImageSpec(8, 8, 3, oiio.HALF)
    header = exr._openexr_header(spec, {"x" * 40: 1}, "piz")  # a name too long for a plain file
    assert exr._header_bytes(header, ["R", "G", "B"]) is None
    assert not exr._write_piz(tmp_path / "a.exr", np.zeros((8, 8, 3), np.float16), spec, header)
    assert not (tmp_path / "a.exr").exists()


def test_the_encoder_is_used_only_with_the_openexr_releases_it_was_checked_against():
    import OpenEXR
    assert piz.matches_openexr(OpenEXR.__version__)  # the release these tests run against
    assert piz.matches_openexr("3.5.0") and piz.matches_openexr("3.5.12")
    for other in ("3.4.9", "3.6.0", "4.0.0", "", "unknown", "3"):
        assert not piz.matches_openexr(other), other


def test_openexr_writes_the_same_piz_bytes_when_asked_or_when_its_release_was_not_checked(
        tmp_path, cli, monkeypatch):
    """A zip-to-piz render by usdsprite's encoder, by OpenEXR's (``--piz-encoder openexr``),
    and by OpenEXR's again because the OpenEXR package is a release the encoder was not
    checked against (said once): the same files, byte for byte."""
    import hashlib

    from test_render import _plates, _remap_over
    _plates(tmp_path / "plates", 40, compression="zip")
    _remap_over(tmp_path, "plates/plate.####.exr")
    calls = []
    real = piz.encode_image
    monkeypatch.setattr(piz, "encode_image", lambda *a: calls.append(1) or real(*a))

    def render(out, *extra):
        code, text, err = cli("render", tmp_path / "remap.usda", "-o", tmp_path / out / "s.####.exr",
                              "--compression", "piz", "--reproducible", *extra)
        assert code == 0, err
        return text, {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
                      for p in sorted((tmp_path / out).glob("*.exr"))}
    _, ours = render("ours")
    assert len(calls) == len(ours) == 18
    _, theirs = render("theirs", "--piz-encoder", "openexr")
    assert len(calls) == 18 and theirs == ours
    monkeypatch.setattr(piz, "OPENEXR_SERIES", ((9, 9),))
    text, unchecked = render("unchecked")
    assert len(calls) == 18 and unchecked == ours
    assert text.count("is not a release usdsprite's PIZ encoder was checked against (9.9)") == 1


def test_the_piz_encoder_is_a_render_setting_of_the_command_and_the_manifest(cli, tmp_path):
    from usdsprite.batch.manifest import load_manifest
    from usdsprite.errors import CheckFailed
    code, _, err = cli("render", "r.usda", "-o", "s.####.exr", "--piz-encoder", "openexrr")
    assert code == 2 and "did you mean openexr?" in err
    stage = tmp_path / "s.usda"
    stage.write_text("#usda 1.0\n")
    for value, ok in (("openexr", True), ("oiio", False)):
        (tmp_path / "m.toml").write_text(
            f'[defaults]\nrender = {{ piz_encoder = "{value}" }}\n[[shot]]\nname = "a"\n'
            f'source = {{ stage = "s.usda" }}\ntarget = {{ stage = "s.usda" }}\noutput = "out"\n')
        if ok:
            assert load_manifest(tmp_path / "m.toml")[0].render["piz_encoder"] == "openexr"
        else:
            with pytest.raises(CheckFailed) as info:
                load_manifest(tmp_path / "m.toml")
            assert any("unknown PIZ encoder 'oiio'" in p for p in info.value.problems)
