"""PIZ compression of half-float scanline images, byte for byte what OpenEXR writes.

A zip-to-piz render spends most of its CPU in PIZ encoding. The OpenEXR package builds each
chunk's Huffman code (``hufBuildEncTable``) with a binary heap over the chunk's distinct
values, two pops and a push a merge; here the same tree is made in linear time: the leaves
put in order of (frequency, value) by a counting sort, then the classic two-queue
construction (merged nodes come out in order of weight; among equal weights they are put in
order of value, as the heap breaks ties), so the code lengths and the bytes written are the
package's own. The loops are written for what LLVM makes fast (see each kernel).

A chunk (32 scanlines) is encoded as OpenEXR's ``ImfPizCompressor`` / ``internal_piz.c``
do it: the chunk's values gathered channel by channel, the values that occur mapped to
0..n-1 through a bitmap, a 2D Haar-like wavelet per channel (14-bit arithmetic when the
values fit, else modulo 16-bit), then Huffman coding with run-lengths (a pseudo-symbol
after the largest value). A chunk that does not get smaller is stored raw, as OpenEXR
does. The format is OpenEXR's (BSD-3-Clause); the code is written from its description.

Pure numpy and numba; every kernel releases the interpreter, so the render's worker
threads encode frames side by side. Tests compare every chunk and every file with the
OpenEXR package's, so the encoder is used only with the OpenEXR releases those tests ran
against (:data:`OPENEXR_SERIES`, checked at run time by :func:`matches_openexr`); with any
other, the render writes PIZ through OpenEXR's own encoder and says so once. Why it exists
and how to retire it: ``docs/design/piz-encoder.md``.
"""

from __future__ import annotations

import struct

import numpy as np
from numba import njit

#: OpenEXR release series (major, minor) whose PIZ writer this encoder's byte-for-byte tests
#: (``tests/test_piz.py``) ran against; add one only after they pass with it.
OPENEXR_SERIES = ((3, 5),)

ENCSIZE = (1 << 16) + 1  # every 16-bit value, and the run-length pseudo-symbol after them
LINES = 32  # scanlines a PIZ chunk holds
_SMALL = 4096  # frequencies below this are counting-sorted; the few above, sorted directly
_INF = np.int64(1) << 62


def openexr_version() -> str:
    import OpenEXR
    return getattr(OpenEXR, "__version__", "unknown")


def matches_openexr(version: str | None = None) -> bool:
    """Whether the OpenEXR package (or ``version``, ``"3.5.3"``) is of a series in
    :data:`OPENEXR_SERIES`, whose PIZ bytes this encoder was checked against."""
    parts = (openexr_version() if version is None else version).split(".")
    try:
        return (int(parts[0]), int(parts[1])) in OPENEXR_SERIES
    except (IndexError, ValueError):
        return False


@njit(cache=True, nogil=True)
def _wenc(buf, a, b, w14):
    """One wavelet step on ``buf[a]``, ``buf[b]``: their mean and difference, in place."""
    if w14:  # signed 16-bit arithmetic, for values under 2**14 (the bits read as int16:
        # 9 ms a 1080p RGBA frame against 14 with a test of the sign)
        x = np.int32(np.int16(buf[a]))
        y = np.int32(np.int16(buf[b]))
        buf[a] = np.uint16(np.int16((x + y) >> 1))
        buf[b] = np.uint16(np.int16(x - y))
    else:  # modulo 2**16
        x = np.int32(buf[a])
        y = np.int32(buf[b])
        ao = (x + 32768) & 0xFFFF
        m = (ao + y) >> 1
        d = ao - y
        if d < 0:
            m = (m + 32768) & 0xFFFF
        buf[a] = m
        buf[b] = d & 0xFFFF


@njit(cache=True, nogil=True)
def _wavelet(buf, s0, nx, ny, mx):
    """OpenEXR's ``wav2Encode`` on the ``ny`` x ``nx`` plane at ``buf[s0:]``."""
    w14 = mx < (1 << 14)
    n = min(nx, ny)
    p, p2 = 1, 2
    while p2 <= n:
        py = s0
        ey = s0 + nx * (ny - p2)
        oy1, oy2 = nx * p, nx * p2
        while py <= ey:
            px = py
            ex = py + (nx - p2)
            while px <= ex:
                p01, p10 = px + p, px + oy1
                p11 = p10 + p
                _wenc(buf, px, p01, w14)
                _wenc(buf, p10, p11, w14)
                _wenc(buf, px, p10, w14)
                _wenc(buf, p01, p11, w14)
                px += p2
            if nx & p:  # the odd column
                _wenc(buf, px, px + oy1, w14)
            py += oy2
        if ny & p:  # the odd line
            px = py
            ex = py + (nx - p2)
            while px <= ex:
                _wenc(buf, px, px + p, w14)
                px += p2
        p, p2 = p2, p2 << 1


@njit(cache=True, nogil=True)
def code_lengths(freq, lengths):
    """Huffman code lengths of ``freq`` (``ENCSIZE``; changed: the pseudo-symbol's count set)
    into ``lengths``, the tree OpenEXR's ``hufBuildEncTable`` builds; returns the smallest
    and largest symbol (the largest is the run-length pseudo-symbol)."""
    im = 0
    while freq[im] == 0:
        im += 1
    iM = im
    for i in range(ENCSIZE - 2, im - 1, -1):
        if freq[i]:
            iM = i
            break
    iM += 1
    freq[iM] = 1
    # the symbols that occur, in order, gathered without a branch (a fifth of the range
    # occurs in a noisy chunk, at random: 6.6 ms a frame against 8.5 testing each twice)
    syms = np.empty(iM - im + 1, np.int64)
    nz = 0
    for i in range(im, iM + 1):
        syms[nz] = i
        nz += freq[i] != 0
    # leaves sorted by the key (frequency << 17 | symbol): counting sort on small frequencies
    counts = np.zeros(_SMALL + 1, np.int64)
    nbig = 0
    for j in range(nz):
        f = freq[syms[j]]
        if f >= _SMALL:
            nbig += 1
        else:
            counts[f + 1] += 1
    for f in range(1, _SMALL + 1):
        counts[f] += counts[f - 1]
    nsmall = counts[_SMALL]
    nf = nsmall + nbig
    leaves = np.empty(nf, np.int64)
    big = np.empty(nbig, np.int64)
    nb = 0
    for j in range(nz):
        i = syms[j]
        f = freq[i]
        key = (np.int64(f) << 17) | i
        if f < _SMALL:
            leaves[counts[f]] = key
            counts[f] += 1
        else:
            big[nb] = key
            nb += 1
    for j in range(1, nbig):  # insertion sort: at most values / _SMALL of them (60 at 1080p)
        key = big[j]
        k = j
        while k > 0 and big[k - 1] > key:
            big[k] = big[k - 1]
            k -= 1
        big[k] = key
    leaves[nsmall:] = big
    # two queues: the leaves, and the merged nodes in key order (weights come out in order;
    # equal weights are put in order of symbol by a short insertion at the tail)
    merged = np.empty(nf, np.int64)
    merged_node = np.empty(nf, np.int32)
    parent = np.empty(2 * nf, np.int32)  # nodes: leaf q is q, inner node k is nf + k
    q1 = q2 = q2_end = 0
    for k in range(nf - 1):
        a1 = leaves[q1] if q1 < nf else _INF
        a2 = merged[q2] if q2 < q2_end else _INF
        if a1 < a2:
            a, na = a1, q1
            q1 += 1
        else:
            a, na = a2, merged_node[q2]
            q2 += 1
        b1 = leaves[q1] if q1 < nf else _INF
        b2 = merged[q2] if q2 < q2_end else _INF
        if b1 < b2:
            b, nb = b1, q1
            q1 += 1
        else:
            b, nb = b2, merged_node[q2]
            q2 += 1
        parent[na] = parent[nb] = nf + k
        key = (((a >> 17) + (b >> 17)) << 17) | (b & 0x1FFFF)  # it keeps the second's symbol
        j = q2_end
        while j > q2 and merged[j - 1] > key:
            merged[j] = merged[j - 1]
            merged_node[j] = merged_node[j - 1]
            j -= 1
        merged[j] = key
        merged_node[j] = nf + k
        q2_end += 1
    depth = np.empty(max(nf - 1, 1), np.int32)
    depth[nf - 2] = 0  # the root, the last node made
    for k in range(nf - 3, -1, -1):
        depth[k] = depth[parent[nf + k] - nf] + 1
    lengths[:] = 0
    for q in range(nf):
        lengths[leaves[q] & 0x1FFFF] = depth[parent[q] - nf] + 1
    return im, iM


def reference_code_lengths(freq: np.ndarray) -> tuple[np.ndarray, int, int]:
    """:func:`code_lengths` as OpenEXR's ``hufBuildEncTable`` computes it (a heap of
    (frequency, symbol), each merge adding a bit to every symbol below it): the slow
    reference the tests hold the kernel to."""
    import heapq

    freq = [int(f) for f in freq]
    im = next(i for i, f in enumerate(freq) if f)
    iM = max(i for i, f in enumerate(freq[:ENCSIZE - 1]) if f) + 1
    freq[iM] = 1
    heap = [(f, i) for i, f in enumerate(freq) if f and im <= i <= iM]
    heapq.heapify(heap)
    below = {i: [i] for _, i in heap}
    lengths = np.zeros(ENCSIZE, np.int64)
    while len(heap) > 1:
        fa, a = heapq.heappop(heap)
        fb, b = heapq.heappop(heap)
        for s in below[a] + below[b]:
            lengths[s] += 1
        below[b] += below.pop(a)
        heapq.heappush(heap, (fa + fb, b))
    return lengths, im, iM


def reference_huffman(raw: np.ndarray) -> bytes:
    """:func:`huffman` as OpenEXR's ``hufCompress`` writes it (its table packing and
    ``sendCode``, bits gathered as text), built on :func:`reference_code_lengths`: the slow
    reference the tests hold the kernel to, long codes and runs included."""
    lengths, im, iM = reference_code_lengths(np.bincount(raw, minlength=ENCSIZE))
    lengths = lengths.tolist()
    count = [0] * 59
    for n in lengths:
        count[n] += 1
    start, c = [0] * 59, 0
    for n in range(58, 0, -1):
        start[n], c = c, (c + count[n]) >> 1
    code = {}
    for i, n in enumerate(lengths):
        if n:
            code[i], start[n] = format(start[n], f"0{n}b"), start[n] + 1

    def packed(bits: list[str]) -> bytes:
        text = "".join(bits)
        text += "0" * (-len(text) % 8)
        return int(text, 2).to_bytes(len(text) // 8, "big") if text else b""

    table, i = [], im
    while i <= iM:
        if lengths[i] == 0:
            run = 1
            while i < iM and run < 261 and lengths[i + 1] == 0:
                i, run = i + 1, run + 1
            if run >= 2:
                table += [format(63, "06b"), format(run - 6, "08b")] if run >= 6 else [format(59 + run - 2, "06b")]
                i += 1
                continue
        table.append(format(lengths[i], "06b"))
        i += 1
    data = []
    bounds = np.flatnonzero(np.diff(raw.astype(np.int64))) + 1
    for a, b in zip(np.r_[0, bounds].tolist(), np.r_[bounds, raw.size].tolist()):
        s = int(raw[a])
        for r0 in range(a, b, 256):  # a run of at most 255 repeats at a time
            repeats = min(b - r0, 256) - 1
            n = len(code[s])
            if n + len(code[iM]) + 8 < n * repeats:
                data += [code[s], code[iM], format(repeats, "08b")]
            else:
                data += [code[s]] * (repeats + 1)
    table_bytes, nbits = packed(table), sum(map(len, data))
    return struct.pack("<5i", im, iM, len(table_bytes), nbits, 0) + table_bytes + packed(data)


@njit(cache=True, nogil=True)
def canonical_codes(lengths, codes):
    """OpenEXR's canonical code of each symbol from its length (``hufCanonicalCodeTable``:
    the longest codes numbered first), as ``code << 6 | length`` (a code has at most 58 bits:
    one load a symbol where the encoder looks both up)."""
    # counted in four histograms, so that a run of equal lengths is not one chain of
    # increments of one counter (5.0 ms a frame against 3.8)
    counts = np.zeros((4, 59), np.int64)
    for i in range(ENCSIZE):
        counts[i & 3, lengths[i]] += 1
    first = counts[0] + counts[1] + counts[2] + counts[3]
    c = 0
    for n in range(58, 0, -1):
        c, first[n] = (c + first[n]) >> 1, c
    for i in range(ENCSIZE):
        n = lengths[i]
        codes[i] = 0
        if n > 0:
            codes[i] = (np.uint64(first[n]) << np.uint64(6)) | np.uint64(n)
            first[n] += 1


@njit(cache=True, nogil=True)
def _word(out, p, w):
    """The low 32 bits of ``w`` at ``out[p:p + 4]``, most significant byte first."""
    out[p] = (w >> np.uint64(24)) & np.uint64(255)
    out[p + 1] = (w >> np.uint64(16)) & np.uint64(255)
    out[p + 2] = (w >> np.uint64(8)) & np.uint64(255)
    out[p + 3] = w & np.uint64(255)


@njit(cache=True, nogil=True)
def _put(out, p, c, lc, bits, n):
    """Append the ``n`` low bits of ``bits`` to the stream (``c``: pending bits, ``lc``
    of them, fewer than 32), most significant first; whole 32-bit words are written."""
    while n > 0:
        m = min(n, 32)  # a code of up to 58 bits goes in two parts
        n -= m
        c = (c << np.uint64(m)) | ((bits >> np.uint64(n)) & np.uint64((1 << m) - 1))
        lc += m
        if lc >= 32:
            lc -= 32
            _word(out, p, c >> np.uint64(lc))
            p += 4
    return p, c, lc


@njit(cache=True, nogil=True)
def _flush(out, p, c, lc):
    """The pending bits as bytes, the last one padded with zeros; returns the end."""
    while lc >= 8:
        lc -= 8
        out[p] = (c >> np.uint64(lc)) & np.uint64(255)
        p += 1
    if lc:
        out[p] = (c << np.uint64(8 - lc)) & np.uint64(255)
        p += 1
    return p


@njit(cache=True, nogil=True)
def _write_u32(out, p, v):
    for b in range(4):
        out[p + b] = (v >> (8 * b)) & 255


@njit(cache=True, nogil=True)
def _data(raw, out, p0, codes, run_code):
    """The symbols of ``raw`` coded into ``out[p0:]``; returns the end and the pending bits.
    The common case (a symbol not repeated, a code of up to 32 bits) is the loop's own, its
    position unsigned (no test for a negative index) and the rest in :func:`_repeat`, which
    keeps the loop's variables in registers (24.5 ms a frame against 30)."""
    p = np.uint64(p0)
    c, lc = np.uint64(0), np.uint64(0)
    total = raw.shape[0]
    run = 0
    s = raw[0]
    for k in range(1, total + 1):
        if k < total:
            v = raw[k]
            if run < 255 and v == s:
                run += 1
                continue
        e = codes[s]
        n = e & np.uint64(63)
        if run == 0 and n <= np.uint64(32):
            c = (c << n) | (e >> np.uint64(6))
            lc += n
            if lc >= np.uint64(32):
                lc -= np.uint64(32)
                w = c >> lc
                out[p] = (w >> np.uint64(24)) & np.uint64(255)
                out[p + np.uint64(1)] = (w >> np.uint64(16)) & np.uint64(255)
                out[p + np.uint64(2)] = (w >> np.uint64(8)) & np.uint64(255)
                out[p + np.uint64(3)] = w & np.uint64(255)
                p += np.uint64(4)
        else:
            q, c, m = _repeat(out, np.int64(p), c, np.int64(lc), e, run, run_code)
            p, lc = np.uint64(q), np.uint64(m)
        if k < total:
            s = raw[k]
            run = 0
    return np.int64(p), c, np.int64(lc)


@njit(cache=True, nogil=True)
def _repeat(out, p, c, lc, e, run, run_code):
    """A symbol (packed code ``e``) followed by ``run`` repeats, or with a code over 32 bits."""
    n, code = np.int64(e & np.uint64(63)), e >> np.uint64(6)
    rl, rc = np.int64(run_code & np.uint64(63)), run_code >> np.uint64(6)
    if n + rl + 8 < n * run:
        p, c, lc = _put(out, p, c, lc, code, n)
        p, c, lc = _put(out, p, c, lc, rc, rl)
        return _put(out, p, c, lc, np.uint64(run), 8)
    for _ in range(run + 1):
        p, c, lc = _put(out, p, c, lc, code, n)
    return p, c, lc


@njit(cache=True, nogil=True)
def huffman(raw, out, o0, freq, lengths, codes):
    """OpenEXR's ``hufCompress`` of ``raw`` into ``out[o0:]``: returns where it ends, or -1
    for a code longer than OpenEXR allows (58 bits; not seen in any chunk one could write)."""
    freq[:] = 0
    for v in raw:
        freq[v] += 1
    im, iM = code_lengths(freq, lengths)
    for i in range(im, iM + 1):
        if lengths[i] > 58:
            return -1
    canonical_codes(lengths, codes)
    # the table: code lengths in 6 bits, runs of unused symbols shortened
    p, c, lc = o0 + 20, np.uint64(0), 0
    i = im
    while i <= iM:
        n = lengths[i]
        if n == 0:
            run = 1
            while i < iM and run < 261 and lengths[i + 1] == 0:
                i += 1
                run += 1
            if run >= 6:
                p, c, lc = _put(out, p, c, lc, np.uint64(63), 6)
                p, c, lc = _put(out, p, c, lc, np.uint64(run - 6), 8)
                i += 1
                continue
            if run >= 2:
                p, c, lc = _put(out, p, c, lc, np.uint64(59 + run - 2), 6)
                i += 1
                continue
        p, c, lc = _put(out, p, c, lc, np.uint64(n), 6)
        i += 1
    p = _flush(out, p, c, lc)
    table_end = p
    # the data: each symbol's code; a run of up to 255 repeats as the symbol, the run code
    # and the count, where that is shorter
    p, c, lc = _data(raw, out, table_end, codes, codes[iM])
    bits = (p - table_end) * 8 + lc
    p = _flush(out, p, c, lc)
    _write_u32(out, o0, im)
    _write_u32(out, o0 + 4, iM)
    _write_u32(out, o0 + 8, table_end - o0 - 20)
    _write_u32(out, o0 + 12, bits)
    _write_u32(out, o0 + 16, 0)
    return p


@njit(cache=True, nogil=True)
def encode_chunk(buf, nx, ny, nch, out, freq, lengths, codes):
    """One chunk: ``buf`` the chunk's values channel by channel (``nch`` planes of ``ny`` x
    ``nx``; changed), the compressed bytes into ``out``; returns their number, -1 when
    OpenEXR's encoder would give up (the chunk is then stored raw, as there)."""
    nd = buf.shape[0]
    bitmap = np.zeros(8192, np.uint8)
    for i in range(nd):
        v = buf[i]
        bitmap[v >> 3] |= np.uint8(1 << (v & 7))
    bitmap[0] &= np.uint8(0xFE)  # zero is taken to be there
    lo, hi = 8191, 0
    for i in range(8192):
        if bitmap[i]:
            lo = min(lo, i)
            hi = max(hi, i)
    lut = np.empty(65536, np.uint16)  # set for the values there are, the only ones looked up
    k = 0
    for i in range(8192):
        bits = bitmap[i] | (1 if i == 0 else 0)
        if bits:
            for j in range(8):
                if bits & (1 << j):
                    lut[8 * i + j] = k
                    k += 1
    for i in range(nd):
        buf[i] = lut[buf[i]]
    out[0], out[1], out[2], out[3] = lo & 255, lo >> 8, hi & 255, hi >> 8
    p = 4
    for i in range(lo, hi + 1):
        out[p] = bitmap[i]
        p += 1
    for ch in range(nch):
        _wavelet(buf, ch * nx * ny, nx, ny, k - 1)
    end = huffman(buf, out, p + 4, freq, lengths, codes)
    if end < 0:
        return -1
    _write_u32(out, p, end - p - 4)
    return end


def scratch_bytes(width: int, channels: int) -> int:
    """The scratch :func:`encode_image` needs for one chunk: its values, and room for the
    longest codes OpenEXR allows (58 bits, under 8 bytes a value)."""
    return 10 * LINES * width * channels + 65536


@njit(cache=True, nogil=True)
def encode_image(pixels, order, y0, out, sizes, scratch):
    """Every chunk of ``pixels`` (H, W, C uint16: half floats' bits) with channels ``order``
    (the file's, sorted by name), each as ``y, size, bytes`` one after another in ``out``
    (at least H * W * C * 2 + 8 bytes a chunk); a chunk's size in ``sizes``; ``scratch``
    bytes as :func:`scratch_bytes` says. Returns the bytes used in ``out``."""
    h, w, nch = pixels.shape
    nbuf = LINES * w * nch
    buf = scratch[:2 * nbuf].view(np.uint16)
    work = scratch[2 * nbuf:]
    freq = np.empty(ENCSIZE, np.int64)
    lengths = np.empty(ENCSIZE, np.int64)
    codes = np.empty(ENCSIZE, np.uint64)
    p = 0
    for ci in range((h + LINES - 1) // LINES):
        r0 = ci * LINES
        ny = min(LINES, h - r0)
        nd = ny * w * nch
        for c in range(nch):  # a line's channel read with its row taken first: 3 ms a frame, not 7
            oc = order[c]
            for y in range(ny):
                row = pixels[r0 + y]
                q = (c * ny + y) * w
                for x in range(w):
                    buf[q + x] = row[x, oc]
        n = encode_chunk(buf[:nd], w, ny, nch, work, freq, lengths, codes)
        raw = nd * 2
        if n < 0 or n >= raw:  # stored as it is: each line's channels one after another
            n = raw
            q = p + 8
            for y in range(r0, r0 + ny):
                for c in range(nch):
                    for x in range(w):
                        v = pixels[y, x, order[c]]
                        out[q] = v & 255
                        out[q + 1] = v >> 8
                        q += 2
        else:
            out[p + 8:p + 8 + n] = work[:n]
        _write_u32(out, p, y0 + r0)
        _write_u32(out, p + 4, n)
        sizes[ci] = n
        p += 8 + n
    return p
